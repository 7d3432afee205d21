"""Area and area centroid of a simple polygon in pixel coordinates (shoelace formula)."""

from __future__ import annotations

import numpy as np


def signed_area_centroid(points) -> tuple[float, tuple[float, float]]:
    """(signed area, (cx, cy)) of a polygon given as a sequence of (x, y) vertices in order;
    the area is positive when the vertices run clockwise on screen (image y down). Plain
    Python: for the handful of vertices of a marker it is faster than numpy."""
    pts = [(float(x), float(y)) for x, y in points]
    a2 = sx = sy = 0.0
    n = len(pts)
    for i in range(n):
        x, y = pts[i]
        xn, yn = pts[(i + 1) % n]
        cr = x * yn - xn * y
        a2 += cr
        sx += (x + xn) * cr
        sy += (y + yn) * cr
    if abs(a2) < 1e-12:
        return 0.0, (sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n)
    return 0.5 * a2, (sx / (3.0 * a2), sy / (3.0 * a2))


def polygon_area_centroid(points) -> tuple[float, np.ndarray]:
    """(area in px^2, centroid (2,)) of a simple polygon given as (N, 2) vertices in order."""
    area, centre = signed_area_centroid(np.asarray(points, dtype=float).reshape(-1, 2))
    return abs(area), np.array(centre)


# The 8 ways of assigning four detected corners of a square to its four known corners:
# 4 cyclic shifts x 2 directions (rows are index orders).
SQUARE_CORNER_ORDERINGS = np.array([np.roll(np.arange(4)[::d], -s) for d in (1, -1)
                                    for s in range(4)])
