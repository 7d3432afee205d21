"""The outline trace: from a seed row, the blob's outline at full resolution on every
``step``-th row (each row's inside interval is walked from the previous row's ends, compiled in
``edge_kernels.trace_blob``; the top and bottom rows are found exactly), and the rough
quadrilateral that approximates the polygon of the interval ends (``cv2.approxPolyDP``).

A hole inside the marker does not matter: a row's interval is its outermost extent.
"""

from __future__ import annotations

import cv2
import numpy as np

from stewart_vision.detection import edge_kernels
from stewart_vision.detection.config import weights64


def trace_quad(image, seed, bounds, cfg, step, eps_list):
    """Trace the blob at ``seed`` within ``bounds`` on every ``step``-th row.

    Returns (outline, perim, ys, ls, rs, touch, quad): the outline polygon (N, 1, 2) int32
    through the boundary pixel centres and its perimeter, the row intervals, the bounds
    reached, and the rough quadrilateral (list of 4 (x, y)) or None when the outline is not a
    convex quadrilateral.
    """
    x_lo, y_lo, x_hi, y_hi = bounds
    xl, xr, y = seed
    xl, xr = max(xl, x_lo), min(xr, x_hi - 1)
    ys, ls, rs, touch = edge_kernels.trace_blob(image, xl, xr, y, x_lo, y_lo, x_hi, y_hi, step,
                                                weights64(cfg), float(cfg.score_threshold))
    n = ys.size
    if n == 0:
        return None, 0.0, ys, ls, rs, touch, None
    outline = np.empty((2 * n, 1, 2), np.int32)
    outline[:n, 0, 0], outline[:n, 0, 1] = ls, ys
    outline[n:, 0, 0], outline[n:, 0, 1] = rs[::-1], ys[::-1]
    perim = cv2.arcLength(outline, True)
    quad = None
    for eps in eps_list:
        ap = cv2.approxPolyDP(outline, eps * perim, True)
        if len(ap) == 4 and cv2.isContourConvex(ap):
            quad = ap.reshape(4, 2).astype(np.float64).tolist()
            break
    return outline, perim, ys, ls, rs, touch, quad
