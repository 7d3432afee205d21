"""The tracker: a camera's detector state between frames (:class:`MarkerTracker`), which
measures a marker found in the previous frame from its corners before it falls back to the
region where it was, then to the full coarse scan."""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from stewart_vision.detection.coarse import clip_roi
from stewart_vision.detection.config import (NO_POINTS, DetectorConfig, MarkerDetection,
                                             check_image)
from stewart_vision.detection.detector import detect_marker, kernel_layout
from stewart_vision.detection.edge_fit import (RECENTRE_HALF_WINDOW_PX, Reject, finish,
                                               measure_quad)
from stewart_vision.detection.square import check_square

__all__ = ['MarkerTracker']


def _refine_tracked(image, prev, cfg, lens):
    """Measure directly from the previous frame's corners (no coarse scan, no outline trace).

    The first edge pass re-centres the windows, so this succeeds while the marker moved less
    than about 3 px; otherwise (or near the image border) it returns None.
    """
    H, W = image.shape[:2]
    quad = prev.corners.tolist()
    xs, ys = [p[0] for p in quad], [p[1] for p in quad]
    m = RECENTRE_HALF_WINDOW_PX + 4
    if min(xs) < m or min(ys) < m or max(xs) > W - 1 - m or max(ys) > H - 1 - m:
        return None
    try:
        corners_u, edges = measure_quad(image, quad, lens, cfg, False)
    except Reject:
        return None
    perim = sum(math.hypot(quad[k][0] - quad[k - 1][0], quad[k][1] - quad[k - 1][1])
                for k in range(4))
    if check_square(corners_u, cfg.max_side_ratio, prev.area, perim) is not None:
        return None
    det = finish(corners_u, edges, quad, lens, cfg, prev.roi, NO_POINTS)
    return det if det.found else None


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
        return clip_roi((math.floor(c[:, 0].min()) - g, math.floor(c[:, 1].min()) - g,
                         math.ceil(c[:, 0].max()) + g + 1, math.ceil(c[:, 1].max()) + g + 1),
                        shape)

    def detect(self, image: np.ndarray, lens=None) -> MarkerDetection:
        check_image(image)
        image = kernel_layout(image)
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
