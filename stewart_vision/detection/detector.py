"""Coarse-to-fine detection of one square coloured marker in an RGB image (paper section 2.2).

Pure numpy/OpenCV, no ROS.  The detector runs in two stages:

1. Coarse scan: only the samples ``image[s//2::s, s//2::s]`` (``s = scale_factor``) are read,
   i.e. about ``1/s**2`` of the pixels (gathered with a cached index: same pixels, faster than
   numpy's strided copy).  Each sample gets the colour score ``w . rgb`` (grey -> 0)
   and samples above ``score_threshold`` are hits.  Hits are grouped by 8-connected components on
   that tiny grid and the groups are tried largest first (ties: the most square bounding box);
   the first group that measures as a marker (or is cut by the border) gives the answer, so a
   smaller same-coloured distractor cannot move it.
2. Fine measurement at full resolution around the group, reading only pixels near the marker's
   outline: from the group's middle sample row the blob's outline is traced on every second
   row (each row's inside interval is walked from the previous row's ends, compiled in
   ``edge_kernels.trace_blob``; the top and bottom rows are found exactly), and the polygon of
   the interval ends gives a rough quadrilateral (``cv2.approxPolyDP``).  A hole inside the
   marker does not matter: a row's interval is its outermost extent.  Each side is then measured
   at sub-pixel precision, in the edge signal ``edge_weights . rgb`` (by default the darkness,
   minus the luma, which a webcam keeps at full resolution while it subsamples the colour):
   near-vertical sides are crossed by image rows, near-horizontal sides by image columns (a few
   pixels near the corners are skipped). For every scanline a short window across the edge is read;
   the signal is turned into area coverage in [0, 1] with inside/outside levels measured locally at
   the two ends of that very window (robust to uneven light), and for an area-sampled straight edge
   ``window_end - sum(coverage)`` is exactly the edge position at the scanline centre. A first
   wide-window pass re-centres the windows, a second narrow pass measures. A least-squares line is
   fitted per side (edge position as a function of the scanline coordinate), one reweighting pass
   drops outliers, and adjacent lines are intersected to give the corners.  The reported ROI is
   the traced blob's bounding box grown by ``roi_margin_px``.

Conventions
-----------
* Pixel coordinates are OpenCV's: the centre of pixel (u, v) = (column, row) is at integer
  coordinates and the pixel covers [u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]; x right, y down.
* Corner order: the four corners are sorted by ``atan2(y - cy, x - cx)`` around the centroid, i.e.
  clockwise as seen on screen, starting with the corner whose angle is closest to -135 degrees
  (the top-left direction).  Corner ``k`` is the intersection of fitted sides ``k - 1`` and ``k``.
* ``area`` is the shoelace area of the fitted quadrilateral, ``centroid`` its polygon (area)
  centroid, not the mean of the corners.
* Lens: when ``lens`` (an object with ``undistort_pixels`` and ``distort_pixels``, both mapping
  (N, 2) pixel coordinates to pixel coordinates) is given, the edge points are measured in the raw
  image, undistorted, the lines are fitted and intersected in undistorted pixels, and the corners
  and the centroid are mapped back with ``distort_pixels`` (raw image pixels).  ``area`` and the
  centroid are then those of the undistorted quadrilateral (the centroid mapped back to raw
  pixels); ``edge_points`` stay in raw pixels.
* The coverage model assumes pixel values that are linear in the covered area (MuJoCo's MSAA
  resolve, a linear camera).  A gamma-encoded image biases the edges by a small amount.

Statuses: CUT_BY_BORDER when the blob comes within 2 px of the image border (or an edge is too
close to it to be measured); NOT_SQUARE when the outline is not a convex quadrilateral, a side is
not straight (edge residual), less than 80 % of a side is a clean edge on its fitted line,
sides or diagonals differ by more than ``max_side_ratio``, a corner angle is more than 35 deg
from 90 deg, or the blob area does not match the fitted quadrilateral;
NOT_FOUND when no blob of the colour (of at least ``min_area_px``) is there.  With several hit
groups, up to three are tried, largest first, and the first FOUND or CUT_BY_BORDER wins.  A notch
into the blob (a U shape) is NOT_SQUARE: through a near-vertical side the outline shows it,
through a near-horizontal one the clean-edge fraction does.  A hole so large that it splits the
coarse hits into separate groups gives NOT_SQUARE too, never a wrong measurement.

Nothing is ever guessed: a result is either ``FOUND`` with all measurements, or a status with a
message and ``corners``/``centroid`` set to ``None``.
"""

from __future__ import annotations

import dataclasses
import functools
import enum
import math
from typing import Optional, Tuple

import cv2
import numpy as np

from stewart_vision import kernel_cache
from stewart_vision.detection import edge_kernels
from stewart_vision.geometry.polygon import signed_area_centroid

__all__ = [
    'DetectionStatus', 'DetectorConfig', 'MarkerDetection', 'MarkerTracker',
    'detect_marker', 'draw_overlay', 'order_corners', 'warm_up',
]

# Internal tuning (not part of the config: they follow from the method, not from the scene).
_BORDER_PX = 2            # a blob this close to the image border is reported CUT_BY_BORDER
_H1 = 6                   # half window of the re-centring pass (rough quad error up to ~3 px)
_H2 = 4                   # half window of the measuring pass
_LEVEL1 = 2               # pixels at each window end used as local levels, first pass
_LEVEL2 = 3               # ... measuring pass
_MIN_EDGE_POINTS = 6      # per side
_PASS1_STEP = 4           # pass 1 reads every 4th scanline
_OUTLINE_STEP = 2         # the blob outline is traced on every 2nd row
_MIN_INLIER_FRACTION = 0.8  # of a side's scanlines (real markers: >= 0.98)
_MAX_EDGE_RMS_PX = 0.5    # RMS residual of the edge points about the fitted line
_MAX_ANGLE_DEV_DEG = 35.0  # interior angles must lie within 90 +- this
_MAX_AREA_MISMATCH = 0.10  # |blob area - quad area| / quad area
_MAX_CANDIDATES = 3       # coarse hit groups tried per frame
_REJECT_SIGMA = 3.0
_REJECT_FLOOR_PX = 0.05


# Minus BT.601 luma: the edge signal of a marker darker than its surround.
DARK_MARKER_EDGE_WEIGHTS = (-0.299, -0.587, -0.114)


class DetectionStatus(enum.Enum):
    FOUND = 'found'
    NOT_FOUND = 'not_found'
    CUT_BY_BORDER = 'cut_by_border'
    NOT_SQUARE = 'not_square'


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
    scale_factor: int = 30
    colour_weights: Tuple[float, float, float] = (-0.5, 1.0, -0.5)
    score_threshold: float = 40.0
    min_area_px: float = 200.0
    roi_margin_px: int = 8
    max_side_ratio: float = 1.5
    coarse_enabled: bool = True
    # The signal whose edges are fitted, as weights of R, G, B, larger inside the marker than
    # around it: the darkness (minus BT.601 luma) of a dark marker on a light plate, which a
    # webcam keeps at full resolution; None: the colour score.
    edge_weights: Optional[Tuple[float, float, float]] = DARK_MARKER_EDGE_WEIGHTS

    def validate(self) -> None:
        """Raise ``ValueError`` with a fix-it message if a value is unusable."""
        s = self.scale_factor
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ValueError(f'scale_factor must be an integer >= 1 (got {s!r}); use e.g. 30 '
                             'for ~150 px markers, or at most about a third of the marker side')
        try:
            w = tuple(float(v) for v in self.colour_weights)
        except (TypeError, ValueError):
            w = ()
        if len(w) != 3 or not all(math.isfinite(v) for v in w):
            raise ValueError(f'colour_weights must be three finite numbers (got '
                             f'{self.colour_weights!r}); e.g. (-0.5, 1.0, -0.5) for green')
        if sum(abs(v) for v in w) == 0.0:
            raise ValueError('colour_weights are all zero, so every pixel scores 0; give the '
                             'marker colour a positive weight, e.g. (-0.5, 1.0, -0.5)')
        if self.edge_weights is not None:
            try:
                e = tuple(float(v) for v in self.edge_weights)
            except (TypeError, ValueError):
                e = ()
            if len(e) != 3 or not all(math.isfinite(v) for v in e) or not any(e):
                raise ValueError(f'edge_weights must be three finite numbers, not all zero (got '
                                 f'{self.edge_weights!r}); e.g. {DARK_MARKER_EDGE_WEIGHTS} for '
                                 'a marker darker than the plate')
        t = self.score_threshold
        if not isinstance(t, (int, float, np.number)) or not math.isfinite(t) or t <= 0:
            raise ValueError(f'score_threshold must be a finite number > 0 (got {t!r}); about '
                             'half the marker score, e.g. 40 grey levels')
        a = self.min_area_px
        if not isinstance(a, (int, float, np.number)) or not math.isfinite(a) or a <= 0:
            raise ValueError(f'min_area_px must be a finite number > 0 (got {a!r}), e.g. 200')
        m = self.roi_margin_px
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 0:
            raise ValueError(f'roi_margin_px must be an integer >= 0 (got {m!r}), e.g. 8')
        r = self.max_side_ratio
        if not isinstance(r, (int, float, np.number)) or not math.isfinite(r) or r <= 1.0:
            raise ValueError(f'max_side_ratio must be a finite number > 1 (got {r!r}); '
                             'e.g. 1.5 accepts moderate perspective')
        if not isinstance(self.coarse_enabled, (bool, np.bool_)):
            raise ValueError(f'coarse_enabled must be True or False (got '
                             f'{self.coarse_enabled!r})')


_EMPTY2 = np.zeros((0, 2), dtype=np.float64)
_EMPTY2.setflags(write=False)
_NO_EDGES = (_EMPTY2, _EMPTY2, _EMPTY2, _EMPTY2)


@dataclasses.dataclass(frozen=True, eq=False)
class MarkerDetection:
    status: DetectionStatus
    corners: Optional[np.ndarray]
    centroid: Optional[np.ndarray]
    area: float
    roi: Optional[Tuple[int, int, int, int]]
    coarse_hits: np.ndarray
    edge_points: Tuple[np.ndarray, ...]
    message: str

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.FOUND


def _fail(status, message, roi, hits, edges=_NO_EDGES):
    return MarkerDetection(status, None, None, float('nan'), roi, hits, edges, message)


def _check_image(image) -> None:
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array, got {type(image).__name__}')
    if image.dtype != np.uint8:
        raise ValueError(f'image must be uint8 RGB, got dtype {image.dtype}; convert with '
                         '(np.clip(img, 0, 1) * 255).round().astype(np.uint8) for float images')
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f'image must have shape (H, W, 3) (RGB), got {image.shape}; expand a '
                         'grey image with np.repeat(img[..., None], 3, axis=2)')
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f'image is empty (shape {image.shape})')


def _kernel_layout(image: np.ndarray) -> np.ndarray:
    """The one array type the compiled kernels see: a read-only C-contiguous (H, W, 3) uint8.
    numba compiles one specialisation per layout and per writable flag, so a BGR view
    (negative stride) or a padded-step image would otherwise stall the first such frame for
    seconds; the copy costs ~1 ms at 1280x960 and is made only for such images. Writable
    images (a message's buffer) get a read-only view (free): in-process frames are read-only,
    and one type instead of two halves the image kernels' compile time. The kernels only
    read the image."""
    if not image.flags.c_contiguous:
        image = np.ascontiguousarray(image)
    if image.flags.writeable:
        image = image.view()
        image.flags.writeable = False
    return image


def order_corners(corners: np.ndarray, centre: Optional[np.ndarray] = None) -> np.ndarray:
    """Index array that puts ``corners`` (4, 2) in the documented order (see module doc)."""
    pts = np.asarray(corners, dtype=np.float64).tolist()
    c = None if centre is None else (float(centre[0]), float(centre[1]))
    return np.array(_order_idx(pts, c), dtype=np.intp)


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


# --------------------------------------------------------------------------------------------
# Edge measurement
# --------------------------------------------------------------------------------------------


class _Reject(Exception):
    def __init__(self, status, message, edges=_NO_EDGES):
        super().__init__(message)
        self.status = status
        self.message = message
        self.edges = edges


def _measure_quad(image, quad, lens, cfg, check_bounds):
    """Sub-pixel corners (list of 4 (x, y), undistorted if ``lens``) and edge points from the
    rough ordered quadrilateral ``quad`` (list of 4 (x, y), image px).

    The per-scanline work runs compiled (``edge_kernels``): two edge passes, then a robust
    line per side through the (undistorted) crossings, intersected at the corners.
    """
    outcome, side, t, cross, xy, ok, tmid, isv, counts, info = edge_kernels.edge_points(
        image, np.asarray(quad, dtype=np.float64), _edge_weights64(cfg),
        float(cfg.score_threshold),
        bool(check_bounds), _H1, _LEVEL1, _H2, _LEVEL2, _PASS1_STEP, _MIN_EDGE_POINTS)
    if outcome != edge_kernels.OK:
        k, a, b = (int(v) for v in info)
        if outcome == edge_kernels.SIDE_TOO_SHORT:
            message = f'side {k} is only {a} px long; too short to measure'
        elif outcome == edge_kernels.SIDE_AT_BORDER:
            raise _Reject(DetectionStatus.CUT_BY_BORDER,
                          f'side {k} lies too close to the image border to measure its edge')
        elif outcome == edge_kernels.SIDE_NOT_CLEAN:
            message = f'side {k}: only {a} of {b} sampled scanlines cross a clean edge'
        else:
            message = 'an edge could not be located'
        raise _Reject(DetectionStatus.NOT_SQUARE, message)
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
            raise _Reject(DetectionStatus.NOT_SQUARE,
                          f'side {k}: only {int(s0l[k])} of {npl[k]} edge points fit a line',
                          edges)
    rmsl = rms.tolist()
    if not max(rmsl) <= _MAX_EDGE_RMS_PX:
        k = int(np.nanargmax(rms))
        raise _Reject(DetectionStatus.NOT_SQUARE,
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
            raise _Reject(DetectionStatus.NOT_SQUARE, 'adjacent sides are parallel', edges)
        corners.append(((q1 * r2 - r1 * q2) / z, (r1 * p2 - p1 * r2) / z))
    return corners, edges


def _check_square(q, max_ratio, blob_area, perim, q_blob=None):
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


# --------------------------------------------------------------------------------------------
# ROI stage
# --------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=32)
def _validated_weights_cached(cfg):
    cfg.validate()
    return np.asarray(cfg.colour_weights, dtype=np.float32)


@functools.lru_cache(maxsize=32)
def _weights64_cached(weights):
    return np.asarray(weights, dtype=np.float64)


def _weights64(cfg):
    """The config's colour weights as float64 (what the compiled kernels take)."""
    try:
        return _weights64_cached(tuple(cfg.colour_weights))
    except TypeError:
        return np.asarray(cfg.colour_weights, dtype=np.float64)


def _edge_weights64(cfg):
    """The weights of the signal whose edges are fitted, as float64."""
    if cfg.edge_weights is None:
        return _weights64(cfg)
    try:
        return _weights64_cached(tuple(cfg.edge_weights))
    except TypeError:
        return np.asarray(cfg.edge_weights, dtype=np.float64)


def _validated_weights(cfg):
    """Validate the config (once per distinct config); its colour weights as float32."""
    try:
        return _validated_weights_cached(cfg)
    except TypeError:               # unhashable field values (e.g. a list): no caching
        cfg.validate()
        return np.asarray(cfg.colour_weights, dtype=np.float32)


def _trace_quad(image, seed, bounds, cfg, step, eps_list):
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
                                                _weights64(cfg), float(cfg.score_threshold))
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


def _measure_blob(image, seed, bounds, cfg, lens, hits, searching):
    """Fine stage for the blob at ``seed`` (xl, xr, y): a row it crosses and the columns it
    lies about between there.

    The blob's outline is traced within ``bounds`` (x0, y0, x1, y1) on every second row,
    reading only pixels near it; approximated by a quadrilateral it places the edge windows,
    whose full-resolution pixels give the sub-pixel sides and corners.  ``searching``: the
    bounds are a search region, and a blob that reaches its boundary is NOT_FOUND.
    """
    H, W = image.shape[:2]
    outline, perim, ys, ls, rs, touch, quad = _trace_quad(
        image, seed, bounds, cfg, _OUTLINE_STEP, (0.02, 0.035, 0.05))
    if outline is None:
        return _fail(DetectionStatus.NOT_FOUND, 'no pixel of the marker colour at the seed',
                     tuple(bounds), hits)
    gx0, gx1 = int(ls.min()), int(rs.max())
    gy0, gy1 = int(ys[0]), int(ys[-1])
    m = cfg.roi_margin_px
    roi = (max(gx0 - m, 0), max(gy0 - m, 0), min(gx1 + m + 1, W), min(gy1 + m + 1, H))
    # outline through the boundary pixel centres -> area of the pixel set (Pick), px^2
    blob_area = cv2.contourArea(outline) + 0.5 * perim + 1.0
    if blob_area < cfg.min_area_px:
        return _fail(DetectionStatus.NOT_FOUND,
                     f'largest blob is {blob_area:.0f} px^2 < min_area_px={cfg.min_area_px:g}',
                     roi, hits)
    if gx0 <= _BORDER_PX or gy0 <= _BORDER_PX or gx1 >= W - 1 - _BORDER_PX \
            or gy1 >= H - 1 - _BORDER_PX:
        return _fail(DetectionStatus.CUT_BY_BORDER,
                     f'blob touches the image border (bbox x {gx0}..{gx1}, y {gy0}..{gy1} in '
                     f'a {W}x{H} image)', roi, hits)
    if searching:
        x0, y0, x1, y1 = bounds
        beyond = (touch & 1 and x0 > 0) or (touch & 2 and y0 > 0) or \
            (touch & 4 and x1 < W) or (touch & 8 and y1 < H)
        if beyond:
            return _fail(DetectionStatus.NOT_FOUND, 'blob extends beyond the search region',
                         roi, hits)
    if quad is None:
        n_vert = len(cv2.approxPolyDP(outline, 0.05 * perim, True))
        return _fail(DetectionStatus.NOT_SQUARE,
                     f'blob outline is not a quadrilateral ({n_vert} vertices)', roi, hits)
    # any cyclic vertex order works: the final corners are put in the documented order
    m = _H1 + 2
    near_border = gx0 < m or gy0 < m or gx1 >= W - m or gy1 >= H - m
    try:
        corners_u, edges = _measure_quad(image, quad, lens, cfg, near_border)
    except _Reject as r:
        # The outline on every second row can put a vertex too far off for the edge windows
        # (steep slants near the envelope's corners): retry once from one on every row.
        full = _trace_quad(image, seed, bounds, cfg, 1, (0.01, 0.02, 0.035))[-1]
        if full is None:
            return _fail(r.status, r.message, roi, hits, r.edges)
        quad = full
        try:
            corners_u, edges = _measure_quad(image, quad, lens, cfg, near_border)
        except _Reject as r2:
            return _fail(r2.status, r2.message, roi, hits, r2.edges)
    corners_raw = None if lens is None else \
        np.asarray(lens.distort_pixels(np.array(corners_u)), dtype=float).tolist()
    why = _check_square(corners_u, cfg.max_side_ratio, blob_area, perim, corners_raw)
    if why is not None:
        return _fail(DetectionStatus.NOT_SQUARE, why, roi, hits, edges)
    return _finish(corners_u, edges, quad, lens, cfg, roi, hits)


def _finish(corners_u, edges, quad, lens, cfg, roi, hits):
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
        return _fail(DetectionStatus.NOT_SQUARE,
                     f'fitted corners are {dev:.1f} px away from the blob outline', roi, hits,
                     edges)
    if area < cfg.min_area_px:
        return _fail(DetectionStatus.NOT_FOUND,
                     f'marker area {area:.0f} px^2 < min_area_px={cfg.min_area_px:g}', roi, hits)
    order = _order_idx(corners, cen)
    return MarkerDetection(DetectionStatus.FOUND, np.array([corners[i] for i in order]),
                           np.array(cen, dtype=np.float64), float(area), roi, hits, edges, '')


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------

_GRID_INDEX = {}


def _coarse_scores(image, s, w32):
    """Colour score of the samples ``image[s//2::s, s//2::s]`` (only those pixels are read)."""
    off = s // 2
    H, W = image.shape[:2]
    if s == 1 or not image.flags.c_contiguous:
        return image[off::s, off::s] @ w32
    key = (H, W, s)
    idx = _GRID_INDEX.get(key)
    if idx is None:
        idx = (np.arange(off, H, s)[:, None] * W + np.arange(off, W, s)).ravel()
        if len(_GRID_INDEX) > 16:
            _GRID_INDEX.clear()
        _GRID_INDEX[key] = idx
    # gathering the samples with a cached index is much faster than numpy's strided copy
    px = image.reshape(-1, 3).take(idx, axis=0)
    return px.astype(np.float32).dot(w32).reshape(len(range(off, H, s)), len(range(off, W, s)))


def _group_seeds(hits, ox, oy, step, limit):
    """Seeds of the 8-connected groups of the hit grid ``hits`` (sample (i, j) is pixel
    (ox + step j, oy + step i)), largest group first (ties: the most square bounding box,
    then scan order), at most ``limit``.  A seed (xl, xr, y) is the group's middle sample row
    and the columns just inside the samples left and right of its bounding box, in pixels
    (not clipped to the image)."""
    # outer contours of the groups (cheaper than connectedComponentsWithStats)
    groups, _ = cv2.findContours(hits, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    st = []
    for c in groups:
        gx, gy, gw, gh = cv2.boundingRect(c)
        # hit count of the group ~ outline area + half its perimeter + 1 (Pick)
        size = cv2.contourArea(c) + 0.5 * cv2.arcLength(c, True) + 1.0 if len(groups) > 1 else 1
        st.append((gx, gy, gw, gh, size))
    if len(st) > 1:
        st.sort(key=lambda r: (-round(r[4]), -min(r[2], r[3]) / max(r[2], r[3]), r[1], r[0]))
    # from just inside the neighbouring non-hit samples: walking inwards from there, the first
    # inside pixel is the outline even where a hole in the marker covers the outermost hit
    return [(ox + step * (gx - 1) + 1, ox + step * (gx + gw) - 1, oy + step * (gy + gh // 2))
            for gx, gy, gw, gh, _ in st[:limit]]


def _coarse_seeds(image, cfg, w32):
    """Coarse stage: (coarse hits (N, 2) px, seeds of the hit groups to try)."""
    s = cfg.scale_factor if cfg.coarse_enabled else 1
    off = s // 2
    hits = np.greater(_coarse_scores(image, s, w32), cfg.score_threshold).view(np.uint8)
    seeds = _group_seeds(hits, off, off, s, _MAX_CANDIDATES)
    if not seeds:
        return _EMPTY2, seeds
    iy, ix = np.nonzero(hits)
    hits_xy = np.empty((iy.size, 2), dtype=np.float64)
    hits_xy[:, 0] = ix * s + off
    hits_xy[:, 1] = iy * s + off
    return hits_xy, seeds


def _search_seed(image, roi, cfg):
    """The seed of the largest blob in ``roi``, from a grid of half the coarse step, or
    None."""
    x0, y0, x1, y1 = roi
    s = max(1, cfg.scale_factor // 2)
    o = s // 2
    rows, cols = len(range(y0 + o, y1, s)), len(range(x0 + o, x1, s))
    if rows < 1 or cols < 1:
        return None
    hits = edge_kernels.sampled_mask(image, x0 + o, y0 + o, s, rows, cols, _weights64(cfg),
                                     float(cfg.score_threshold))
    seeds = _group_seeds(hits, x0 + o, y0 + o, s, 1)
    return seeds[0] if seeds else None


def _clip_roi(search_roi, shape):
    try:
        x0, y0, x1, y1 = (int(v) for v in search_roi)
    except (TypeError, ValueError):
        raise ValueError(f'search_roi must be (x0, y0, x1, y1) integers, got {search_roi!r}')
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f'search_roi {search_roi!r} is empty: need x0 < x1 and y0 < y1')
    H, W = shape[:2]
    return (min(max(x0, 0), W), min(max(y0, 0), H), min(max(x1, 0), W), min(max(y1, 0), H))


def detect_marker(image: np.ndarray, config: DetectorConfig, search_roi=None,
                  lens=None) -> MarkerDetection:
    """Detect and measure the marker in an RGB uint8 image.

    ``search_roi`` (x0, y0, x1, y1), x1/y1 exclusive: skip the coarse scan and measure directly
    in this region (used by :class:`MarkerTracker`); a blob reaching the region's boundary then
    gives NOT_FOUND.  ``lens``: see the module docstring.
    """
    _check_image(image)
    image = _kernel_layout(image)
    w32 = _validated_weights(config)
    if search_roi is not None:
        roi = _clip_roi(search_roi, image.shape)
        if roi[2] - roi[0] < 3 or roi[3] - roi[1] < 3:
            return _fail(DetectionStatus.NOT_FOUND, 'search_roi lies outside the image', roi,
                         _EMPTY2)
        seed = _search_seed(image, roi, config)
        if seed is None:
            return _fail(DetectionStatus.NOT_FOUND, 'no pixel of the marker colour in the '
                         'search region', roi, _EMPTY2)
        return _measure_blob(image, seed, roi, config, lens, _EMPTY2, True)
    hits_xy, seeds = _coarse_seeds(image, config, w32)
    if not seeds:
        return _fail(DetectionStatus.NOT_FOUND,
                     f'no coarse sample scores above {config.score_threshold:g} (marker colour '
                     f'absent, or smaller than the scan step {config.scale_factor} px)',
                     None, hits_xy)
    first = None
    bounds = (0, 0, image.shape[1], image.shape[0])
    for seed in seeds:
        det = _measure_blob(image, seed, bounds, config, lens, hits_xy, False)
        if det.status in (DetectionStatus.FOUND, DetectionStatus.CUT_BY_BORDER):
            return det
        if first is None:
            first = det
    return first


def _refine_tracked(image, prev, cfg, lens):
    """Measure directly from the previous frame's corners (no coarse scan, no outline trace).

    The first edge pass re-centres the windows, so this succeeds while the marker moved less
    than about 3 px; otherwise (or near the image border) it returns None.
    """
    H, W = image.shape[:2]
    c = prev.corners
    m = _H1 + 4
    if c[:, 0].min() < m or c[:, 1].min() < m or c[:, 0].max() > W - 1 - m \
            or c[:, 1].max() > H - 1 - m:
        return None
    quad = c.tolist()
    try:
        corners_u, edges = _measure_quad(image, quad, lens, cfg, False)
    except _Reject:
        return None
    perim = sum(math.hypot(c[k][0] - c[k - 1][0], c[k][1] - c[k - 1][1]) for k in range(4))
    if _check_square(corners_u, cfg.max_side_ratio, prev.area, perim) is not None:
        return None
    det = _finish(corners_u, edges, quad, lens, cfg, prev.roi, _EMPTY2)
    return det if det.found else None


def warm_up(log=None) -> bool:
    """Compile (or load from numba's cache) the detector's kernels now, so that the first real
    frame is not the one that pays for it; a node calls this while it starts, and
    ``compile_kernels`` after an install. ``log``: called with one line before compiling when
    the cache is cold (``kernel_cache``). Returns True when it was cold.

    Every kernel is compiled for the one image type the detector hands them
    (``_kernel_layout``: read-only C-contiguous uint8; any other layout is converted first),
    through every path that reaches a kernel: the coarse scan, the tracked refinement and the
    search in the tracked region (after a refinement failed), so no frame compiles at run
    time."""
    return kernel_cache.warm_up_group('detector', _exercise_kernels, log)


def _exercise_kernels() -> None:
    from stewart_vision.detection.synthetic import MARKER_RGB, PLATE_RGB
    img = np.empty((120, 160, 3), np.uint8)
    img[:] = PLATE_RGB
    img[30:90, 50:110] = MARKER_RGB
    cfg = DetectorConfig(scale_factor=10)
    detect_marker(img, cfg)                                  # coarse scan, outline, edges
    detect_marker(img, cfg, search_roi=(40, 20, 120, 100))   # search in a tracked region
    tracker = MarkerTracker(cfg)
    tracker.detect(img)
    tracker.detect(img)       # the tracked path


class MarkerTracker:
    """Per-camera detector state.

    Once the marker is found, the next frame is first measured from the previous corners
    (re-centring edge pass; works for motion up to ~3 px), then, if that fails, in the region
    where it was (its bounding box grown by ``scale_factor + roi_margin_px``, coarse scan
    skipped); if that fails too the full coarse scan runs.  ``last_used_tracking`` tells whether
    the last call succeeded from the tracked state.
    """

    def __init__(self, config: DetectorConfig):
        config.validate()
        self.config = config
        self.last_used_tracking = False
        self._last: Optional[MarkerDetection] = None

    def reset(self) -> None:
        self._last = None
        self.last_used_tracking = False

    def tracked_roi(self, shape) -> Optional[Tuple[int, int, int, int]]:
        if self._last is None:
            return None
        c = self._last.corners
        g = self.config.scale_factor + self.config.roi_margin_px
        return _clip_roi((math.floor(c[:, 0].min()) - g, math.floor(c[:, 1].min()) - g,
                          math.ceil(c[:, 0].max()) + g + 1, math.ceil(c[:, 1].max()) + g + 1),
                         shape)

    def detect(self, image: np.ndarray, lens=None) -> MarkerDetection:
        _check_image(image)
        image = _kernel_layout(image)
        if self._last is not None and self._last.corners is not None:
            det = _refine_tracked(image, self._last, self.config, lens)
            if det is None:
                det = detect_marker(image, self.config, search_roi=self.tracked_roi(image.shape),
                                    lens=lens)
            if det.found:
                self._last = det
                self.last_used_tracking = True
                return det
        self.last_used_tracking = False
        det = detect_marker(image, self.config, lens=lens)
        self._last = det if det.found else None
        return det


_STATUS_COLOURS = {
    DetectionStatus.FOUND: (0, 255, 0),
    DetectionStatus.NOT_FOUND: (255, 0, 0),
    DetectionStatus.CUT_BY_BORDER: (255, 160, 0),
    DetectionStatus.NOT_SQUARE: (255, 0, 255),
}


def draw_overlay(image: np.ndarray, detection: MarkerDetection) -> np.ndarray:
    """Return an RGB copy of ``image`` with the detection drawn on it (debug view)."""
    _check_image(image)
    out = np.ascontiguousarray(image).copy()
    H, W = out.shape[:2]
    lw = max(1, round(max(H, W) / 640))
    sh = 4
    f = float(1 << sh)

    def pt(p):
        return (int(round(p[0] * f)), int(round(p[1] * f)))

    for x, y in np.asarray(detection.coarse_hits).reshape(-1, 2):
        cv2.circle(out, pt((x, y)), int(2 * lw * f), (255, 255, 0), -1, cv2.LINE_AA, sh)
    if detection.roi is not None:
        x0, y0, x1, y1 = detection.roi
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (0, 200, 255), lw)
    for pts in detection.edge_points:
        for p in np.asarray(pts).reshape(-1, 2)[::2]:
            cv2.circle(out, pt(p), int(lw * f), (255, 0, 0), -1, cv2.LINE_AA, sh)
    colour = _STATUS_COLOURS.get(detection.status, (255, 255, 255))
    if detection.corners is not None:
        c = detection.corners
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            d = b - a
            cv2.line(out, pt(a - 0.1 * d), pt(b + 0.1 * d), colour, lw, cv2.LINE_AA, sh)
        for k, p in enumerate(c):
            cv2.circle(out, pt(p), int(4 * lw * f), (255, 255, 255), lw, cv2.LINE_AA, sh)
            cv2.putText(out, str(k), (int(p[0]) + 6 * lw, int(p[1]) - 6 * lw),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4 * lw, (255, 255, 255), lw, cv2.LINE_AA)
    if detection.centroid is not None:
        cx, cy = detection.centroid
        r = 6 * lw
        cv2.line(out, pt((cx - r, cy)), pt((cx + r, cy)), (255, 255, 255), lw, cv2.LINE_AA, sh)
        cv2.line(out, pt((cx, cy - r)), pt((cx, cy + r)), (255, 255, 255), lw, cv2.LINE_AA, sh)
    text = detection.status.value
    if detection.found:
        text += f'  area {detection.area:.1f} px^2'
    elif detection.message:
        text += ': ' + detection.message
    cv2.putText(out, text[:90], (5, 15 * lw), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * lw, colour, lw,
                cv2.LINE_AA)
    return out
