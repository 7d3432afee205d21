"""The edge fit: from a rough quadrilateral, each side measured at sub-pixel precision and
the corners where the fitted sides meet; then the finished, ordered result.

The edge signal is ``edge_weights . rgb`` (by default the darkness, minus the luma, which a
webcam keeps at full resolution while it subsamples the colour). Near-vertical sides are
crossed by image rows, near-horizontal sides by image columns (a few pixels near the corners
are skipped). For every scanline a short window across the edge is read; the signal is turned
into area coverage in [0, 1] with inside/outside levels measured locally at the two ends of
that very window (robust to uneven light), and for an area-sampled straight edge
``window_end - sum(coverage)`` is exactly the edge position at the scanline centre. A first
wide-window pass re-centres the windows, a second narrow pass measures, its window centred on
the crossing at sub-pixel precision and sized to the side's edge width, so that a symmetric
blur leaves the crossing where it was (both compiled in ``edge_kernels.edge_points``; why:
docs/design/edge-fit.md). A least-squares line is fitted per side (edge position as a
function of the scanline coordinate), one reweighting pass drops outliers
(``edge_kernels.fit_sides``), and adjacent lines are intersected to give the corners.
"""

from __future__ import annotations

import math

import numpy as np

from stewart_vision.detection import edge_kernels
from stewart_vision.detection.config import (NO_EDGES, DetectionStatus, MarkerDetection,
                                             edge_weights64, failed)
from stewart_vision.geometry.polygon import signed_area_centroid

__all__ = ['RECENTRE_HALF_WINDOW_PX', 'Reject', 'finish', 'measure_quad']

# Internal tuning (not part of the config: they follow from the method, not from the scene).
# half window of the re-centring pass (rough quad error up to ~3 px)
RECENTRE_HALF_WINDOW_PX = 6
_H2 = 4                   # half window of the measuring pass
_LEVEL1 = 2               # pixels at each window end used as local levels, first pass
_LEVEL2 = 3               # ... measuring pass
_MIN_EDGE_POINTS = 6      # per side
_PASS1_STEP = 4           # pass 1 reads every 4th scanline
_MIN_INLIER_FRACTION = 0.8  # of a side's scanlines (real markers: >= 0.98)
_MAX_EDGE_RMS_PX = 0.5    # RMS residual of the edge points about the fitted line
_REJECT_SIGMA = 3.0
_REJECT_FLOOR_PX = 0.05


def _order_idx(pts, centre=None):
    if centre is None:
        cx = sum(p[0] for p in pts) / len(pts)
        cy = sum(p[1] for p in pts) / len(pts)
    else:
        cx, cy = centre
    ang = [math.atan2(y - cy, x - cx) for x, y in pts]
    idx = sorted(range(len(pts)), key=ang.__getitem__)
    dev = [abs((ang[i] + 1.75 * math.pi) % (2.0 * math.pi) - math.pi) for i in idx]
    s = dev.index(min(dev))
    return idx[s:] + idx[:s]


class Reject(Exception):
    """The sides could not be measured: the ``status`` and ``message`` of the result, with the
    edge points measured so far."""

    def __init__(self, status, message, edges=NO_EDGES):
        super().__init__(message)
        self.status = status
        self.message = message
        self.edges = edges


def measure_quad(image, quad, lens, cfg, check_bounds):
    """Sub-pixel corners (list of 4 (x, y), undistorted if ``lens``) and edge points from the
    rough ordered quadrilateral ``quad`` (list of 4 (x, y), image px).

    The per-scanline work runs compiled (``edge_kernels``): two edge passes, then a robust
    line per side through the (undistorted) crossings, intersected at the corners.
    """
    outcome, side, t, cross, xy, ok, tmid, isv, counts, info = edge_kernels.edge_points(
        image, np.asarray(quad, dtype=np.float64), edge_weights64(cfg),
        float(cfg.score_threshold),
        bool(check_bounds), RECENTRE_HALF_WINDOW_PX, _LEVEL1, _H2, _LEVEL2, _PASS1_STEP,
        _MIN_EDGE_POINTS)
    if outcome != edge_kernels.OK:
        k, a, b = (int(v) for v in info)
        if outcome == edge_kernels.SIDE_TOO_SHORT:
            message = f'side {k} is only {a} px long; too short to measure'
        elif outcome == edge_kernels.SIDE_AT_BORDER:
            raise Reject(DetectionStatus.CUT_BY_BORDER,
                         f'side {k} lies too close to the image border to measure its edge')
        elif outcome == edge_kernels.SIDE_NOT_CLEAN:
            message = f'side {k}: only {a} of {b} sampled scanlines cross a clean edge'
        else:
            message = 'an edge could not be located'
        raise Reject(DetectionStatus.NOT_SQUARE, message)
    isv_l = isv.tolist()
    # per scanline: ft = scan coordinate, fu = crossing coordinate (undistorted with a lens)
    if lens is not None:
        und = np.asarray(lens.undistort_pixels(xy), dtype=np.float64)
        if und.shape != xy.shape:
            raise ValueError('lens.undistort_pixels must return an (N, 2) array')
        rows_cross = isv[side]
        ft = np.where(rows_cross, und[:, 1], und[:, 0])
        fu = np.where(rows_cross, und[:, 0], und[:, 1])
    else:
        ft, fu = t, cross
    a, b, s0, rms, ok = edge_kernels.fit_sides(ft, fu, side, tmid, ok, _REJECT_SIGMA,
                                               _REJECT_FLOOR_PX)
    s0l, npl = s0.tolist(), counts.tolist()
    pts = xy[ok]
    e0 = round(s0l[0])
    e1 = e0 + round(s0l[1])
    e2 = e1 + round(s0l[2])
    edges = (pts[:e0], pts[e0:e1], pts[e1:e2], pts[e2:])
    for k in range(4):
        if s0l[k] < max(_MIN_EDGE_POINTS, _MIN_INLIER_FRACTION * npl[k]):
            raise Reject(DetectionStatus.NOT_SQUARE,
                         f'side {k}: only {int(s0l[k])} of {npl[k]} edge points fit a line',
                         edges)
    rmsl = rms.tolist()
    if not max(rmsl) <= _MAX_EDGE_RMS_PX:
        k = int(np.nanargmax(rms))
        raise Reject(DetectionStatus.NOT_SQUARE,
                     f'side {k} is not straight: edge residual {rmsl[k]:.2f} px RMS '
                     f'> {_MAX_EDGE_RMS_PX} px', edges)
    # lines as (p, q, r): p x + q y + r = 0
    lines = []
    for ak, bk, tm, v in zip(a.tolist(), b.tolist(), tmid.tolist(), isv_l):
        c0 = ak - bk * tm
        lines.append((1.0, -bk, -c0) if v else (-bk, 1.0, -c0))
    corners = []
    for k in range(4):
        p1, q1, r1 = lines[k - 1]
        p2, q2, r2 = lines[k]
        z = p1 * q2 - q1 * p2
        if abs(z) < 1e-9:
            raise Reject(DetectionStatus.NOT_SQUARE, 'adjacent sides are parallel', edges)
        corners.append(((q1 * r2 - r1 * q2) / z, (r1 * p2 - p1 * r2) / z))
    return corners, edges


def finish(corners_u, edges, quad, lens, cfg, roi, hits):
    """Area, centroid, mapping back through the lens, last checks, ordered result."""
    area, cen = signed_area_centroid(corners_u)
    area = abs(area)
    if lens is not None:
        back = np.asarray(lens.distort_pixels(np.array(corners_u + [cen])), dtype=np.float64)
        corners, cen = back[:4].tolist(), back[4].tolist()
    else:
        corners = corners_u
    dev = max(math.hypot(c[0] - r[0], c[1] - r[1]) for c, r in zip(corners, quad))
    if dev > 6.0 + 0.05 * math.sqrt(area):
        return failed(DetectionStatus.NOT_SQUARE,
                      f'fitted corners are {dev:.1f} px away from the blob outline', roi, hits,
                      edges)
    if area < cfg.min_area_px:
        return failed(DetectionStatus.NOT_FOUND,
                      f'marker area {area:.0f} px^2 < min_area_px={cfg.min_area_px:g}', roi,
                      hits)
    order = _order_idx(corners, cen)
    return MarkerDetection(DetectionStatus.FOUND, np.array([corners[i] for i in order]),
                           np.array(cen, dtype=np.float64), float(area), roi, hits, edges, '')
