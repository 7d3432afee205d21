"""Area and area centroid of a simple polygon in pixel coordinates (shoelace formula)."""

from __future__ import annotations

import numpy as np


def polygon_area_centroid(points: np.ndarray) -> tuple[float, np.ndarray]:
    """(area in px^2, centroid (2,)) of a simple polygon given as (N, 2) vertices in order."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2.0
    if abs(a) < 1e-12:
        return 0.0, p.mean(axis=0)
    cx = ((x + xn) * cross).sum() / (6.0 * a)
    cy = ((y + yn) * cross).sum() / (6.0 * a)
    return float(abs(a)), np.array([cx, cy])


# The 8 ways of assigning four detected corners of a square to its four known corners:
# 4 cyclic shifts x 2 directions (rows are index orders).
SQUARE_CORNER_ORDERINGS = np.array([np.roll(np.arange(4)[::d], -s) for d in (1, -1)
                                    for s in range(4)])
