"""Coarse-to-fine detection of one square coloured marker in an RGB image (paper section 2.2):
the public entry, :func:`detect_marker`, and the kernels' warm-up. Pure numpy/OpenCV, no ROS.

The detector runs in two stages, one module each besides this one:

1. Coarse scan (:mod:`.coarse`): only about ``1/scale_factor**2`` of the pixels are read.
   Each sample gets the colour score ``w . rgb`` (grey -> 0) and samples above
   ``score_threshold`` are hits.  Hits are grouped by 8-connected components on that tiny grid
   and the groups are tried largest first (ties: the most square bounding box); the first
   group that measures as a marker (or is cut by the border) gives the answer, so a smaller
   same-coloured distractor cannot move it.
2. Fine measurement at full resolution around the group, reading only pixels near the marker's
   outline: from the group's middle sample row the blob's outline is traced on every second
   row and approximated by a rough quadrilateral (:mod:`.outline`); each side is then measured
   at sub-pixel precision in the edge signal ``edge_weights . rgb`` and adjacent fitted sides
   are intersected to give the corners (:mod:`.edge_fit`); the quadrilateral must pass the
   square checks (:mod:`.square`).  With ``jpeg_quality`` set (an MJPEG stream) the corners
   are refined before those checks by a fit that knows the JPEG's quantisation
   (:mod:`.jpeg_fit`); where that fit cannot be trusted the edge fit's corners stand.  The
   reported ROI is the traced blob's bounding box grown by ``roi_margin_px``.

:class:`~stewart_vision.detection.tracker.MarkerTracker` keeps the state between a camera's
frames; the configuration and result types are in :mod:`.config`, the compiled kernels in
:mod:`.edge_kernels`.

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

import cv2
import numpy as np

from stewart_vision import kernel_cache
from stewart_vision.detection.coarse import clip_roi, coarse_seeds, search_seed
from stewart_vision.detection.config import (NO_POINTS, DetectionStatus, DetectorConfig,
                                             MarkerDetection, check_image, failed,
                                             validated_weights)
from stewart_vision.detection.edge_fit import (RECENTRE_HALF_WINDOW_PX, Reject, finish,
                                               measure_quad)
from stewart_vision.detection.edge_kernels import kernel_layout
from stewart_vision.detection.jpeg_fit import refine_corners
from stewart_vision.detection.outline import trace_quad
from stewart_vision.detection.square import check_square

__all__ = ['detect_marker', 'warm_up']

_BORDER_PX = 2            # a blob this close to the image border is reported CUT_BY_BORDER
_OUTLINE_STEP = 2         # the blob outline is traced on every 2nd row


def _measure_blob(image, seed, bounds, cfg, lens, hits, searching):
    """Fine stage for the blob at ``seed`` (xl, xr, y): a row it crosses and the columns it
    lies about between there.

    The blob's outline is traced within ``bounds`` (x0, y0, x1, y1) on every second row,
    reading only pixels near it; approximated by a quadrilateral it places the edge windows,
    whose full-resolution pixels give the sub-pixel sides and corners.  ``searching``: the
    bounds are a search region, and a blob that reaches its boundary is NOT_FOUND.
    """
    H, W = image.shape[:2]
    outline, perim, ys, ls, rs, touch, quad = trace_quad(
        image, seed, bounds, cfg, _OUTLINE_STEP, (0.02, 0.035, 0.05))
    if outline is None:
        return failed(DetectionStatus.NOT_FOUND, 'no pixel of the marker colour at the seed',
                      tuple(bounds), hits)
    gx0, gx1 = int(ls.min()), int(rs.max())
    gy0, gy1 = int(ys[0]), int(ys[-1])
    m = cfg.roi_margin_px
    roi = (max(gx0 - m, 0), max(gy0 - m, 0), min(gx1 + m + 1, W), min(gy1 + m + 1, H))
    # outline through the boundary pixel centres -> area of the pixel set (Pick), px^2
    blob_area = cv2.contourArea(outline) + 0.5 * perim + 1.0
    if blob_area < cfg.min_area_px:
        return failed(DetectionStatus.NOT_FOUND,
                      f'largest blob is {blob_area:.0f} px^2 < min_area_px={cfg.min_area_px:g}',
                      roi, hits)
    if gx0 <= _BORDER_PX or gy0 <= _BORDER_PX or gx1 >= W - 1 - _BORDER_PX \
            or gy1 >= H - 1 - _BORDER_PX:
        return failed(DetectionStatus.CUT_BY_BORDER,
                      f'blob touches the image border (bbox x {gx0}..{gx1}, y {gy0}..{gy1} in '
                      f'a {W}x{H} image)', roi, hits)
    if searching:
        x0, y0, x1, y1 = bounds
        beyond = (touch & 1 and x0 > 0) or (touch & 2 and y0 > 0) or \
            (touch & 4 and x1 < W) or (touch & 8 and y1 < H)
        if beyond:
            return failed(DetectionStatus.NOT_FOUND, 'blob extends beyond the search region',
                          roi, hits)
    if quad is None:
        n_vert = len(cv2.approxPolyDP(outline, 0.05 * perim, True))
        return failed(DetectionStatus.NOT_SQUARE,
                      f'blob outline is not a quadrilateral ({n_vert} vertices)', roi, hits)
    # any cyclic vertex order works: the final corners are put in the documented order
    m = RECENTRE_HALF_WINDOW_PX + 2
    near_border = gx0 < m or gy0 < m or gx1 >= W - m or gy1 >= H - m
    try:
        corners_u, edges = measure_quad(image, quad, lens, cfg, near_border)
    except Reject as r:
        # The outline on every second row can put a vertex too far off for the edge windows
        # (steep slants near the envelope's corners): retry once from one on every row.
        full = trace_quad(image, seed, bounds, cfg, 1, (0.01, 0.02, 0.035))[-1]
        if full is None:
            return failed(r.status, r.message, roi, hits, r.edges)
        quad = full
        try:
            corners_u, edges = measure_quad(image, quad, lens, cfg, near_border)
        except Reject as r2:
            return failed(r2.status, r2.message, roi, hits, r2.edges)
    if cfg.jpeg_quality:
        refined = refine_corners(image, corners_u, cfg.jpeg_quality, lens)
        if refined is not None:
            corners_u = refined.tolist()
    corners_raw = None if lens is None else \
        np.asarray(lens.distort_pixels(np.array(corners_u)), dtype=float).tolist()
    why = check_square(corners_u, cfg.max_side_ratio, blob_area, perim, corners_raw)
    if why is not None:
        return failed(DetectionStatus.NOT_SQUARE, why, roi, hits, edges)
    return finish(corners_u, edges, quad, lens, cfg, roi, hits)


def detect_marker(image: np.ndarray, config: DetectorConfig, search_roi=None,
                  lens=None) -> MarkerDetection:
    """Detect and measure the marker in an RGB uint8 image.

    ``search_roi`` (x0, y0, x1, y1), x1/y1 exclusive: skip the coarse scan and measure directly
    in this region (used by :class:`~stewart_vision.detection.tracker.MarkerTracker`); a blob
    reaching the region's boundary then gives NOT_FOUND.  ``lens``: see the module docstring.
    """
    check_image(image)
    image = kernel_layout(image)
    w32 = validated_weights(config)
    if search_roi is not None:
        roi = clip_roi(search_roi, image.shape)
        if roi[2] - roi[0] < 3 or roi[3] - roi[1] < 3:
            return failed(DetectionStatus.NOT_FOUND, 'search_roi lies outside the image', roi,
                          NO_POINTS)
        seed = search_seed(image, roi, config)
        if seed is None:
            return failed(DetectionStatus.NOT_FOUND, 'no pixel of the marker colour in the '
                          'search region', roi, NO_POINTS)
        return _measure_blob(image, seed, roi, config, lens, NO_POINTS, True)
    hits_xy, seeds = coarse_seeds(image, config, w32)
    if not seeds:
        return failed(DetectionStatus.NOT_FOUND,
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


def warm_up(log=None) -> bool:
    """Compile (or load from numba's cache) the detector's kernels now, so that the first real
    frame is not the one that pays for it; a node calls this while it starts, and
    ``compile_kernels`` after an install. ``log``: called with one line before compiling when
    the cache is cold (``kernel_cache``). Returns True when it was cold.

    Every kernel is compiled for the one image type the detector hands them
    (``kernel_layout``: read-only C-contiguous uint8; any other layout is converted first),
    through every path that reaches a kernel: the coarse scan, the tracked refinement and the
    search in the tracked region (after a refinement failed) and the compression-aware fit
    of a JPEG stream, so no frame compiles at run time."""
    return kernel_cache.warm_up_group('detector', _exercise_kernels, log)


def _exercise_kernels() -> None:
    # imported here: the tracker is built on detect_marker (tracker imports this module)
    from stewart_vision.detection.synthetic import MARKER_RGB, PLATE_RGB
    from stewart_vision.detection.tracker import MarkerTracker
    img = np.empty((120, 160, 3), np.uint8)
    img[:] = PLATE_RGB
    img[30:90, 50:110] = MARKER_RGB
    cfg = DetectorConfig(scale_factor=10)
    detect_marker(img, cfg)                                  # coarse scan, outline, edges
    detect_marker(img, cfg, search_roi=(40, 20, 120, 100))   # search in a tracked region
    tracker = MarkerTracker(cfg)
    tracker.detect(img)
    tracker.detect(img)       # the tracked path
    detect_marker(img, DetectorConfig(scale_factor=10, jpeg_quality=80))  # the JPEG fit
