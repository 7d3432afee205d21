"""The square checks: whether a fitted quadrilateral is a plausible view of the square marker
(convex, sides and diagonals within ``max_side_ratio``, corner angles near 90 deg, its area
that of the traced blob)."""

from __future__ import annotations

import math

from stewart_vision.geometry.polygon import signed_area_centroid

_MAX_ANGLE_DEV_DEG = 35.0  # interior angles must lie within 90 +- this
_MAX_AREA_MISMATCH = 0.10  # |blob area - quad area| / quad area


def check_square(q, max_ratio, blob_area, perim, q_blob=None):
    """Reason why the quadrilateral ``q`` (list of 4 (x, y)) is not a plausible square, or
    None. ``q_blob``: the same quadrilateral in the pixels blob_area was measured in (raw
    pixels, when ``q`` is undistorted); default ``q``."""
    e = [(q[(i + 1) % 4][0] - q[i][0], q[(i + 1) % 4][1] - q[i][1]) for i in range(4)]
    cross = [e[i][0] * e[(i + 1) % 4][1] - e[i][1] * e[(i + 1) % 4][0] for i in range(4)]
    if not (min(cross) > 0 or max(cross) < 0):
        return 'fitted quadrilateral is not convex'
    side = [math.hypot(*v) for v in e]
    if max(side) > max_ratio * min(side):
        return (f'side lengths {", ".join(f"{v:.1f}" for v in side)} px differ by more than '
                f'max_side_ratio={max_ratio:g}')
    d1 = math.hypot(q[2][0] - q[0][0], q[2][1] - q[0][1])
    d2 = math.hypot(q[3][0] - q[1][0], q[3][1] - q[1][1])
    if max(d1, d2) > max_ratio * min(d1, d2):
        return f'diagonals {d1:.1f} and {d2:.1f} px differ by more than max_side_ratio'
    for i in range(4):
        j = (i + 1) % 4
        cosang = -(e[i][0] * e[j][0] + e[i][1] * e[j][1]) / (side[i] * side[j])
        dev = abs(math.degrees(math.acos(max(-1.0, min(1.0, cosang)))) - 90.0)
        if dev > _MAX_ANGLE_DEV_DEG:
            return f'a corner angle is {dev:.0f} deg away from 90 deg'
    area = abs(signed_area_centroid(q if q_blob is None else q_blob)[0])
    if abs(blob_area - area) > _MAX_AREA_MISMATCH * area + perim:
        return (f'blob area {blob_area:.0f} px^2 does not match the fitted quadrilateral '
                f'({area:.0f} px^2)')
    return None
