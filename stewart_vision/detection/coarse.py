"""The coarse scan: the colour score of a sparse grid of samples, the 8-connected groups of
the samples above ``score_threshold`` and the seed of each group from which the outline is
traced (largest group first); the same on a finer grid inside a search region; and a search
region clipped to the image.

Only the samples ``image[s//2::s, s//2::s]`` (``s = scale_factor``) are read, i.e. about
``1/s**2`` of the pixels, gathered with a cached index (the same pixels, faster than numpy's
strided copy).
"""

from __future__ import annotations

import cv2
import numpy as np

from stewart_vision.detection import edge_kernels
from stewart_vision.detection.config import NO_POINTS, weights64

_MAX_CANDIDATES = 3       # coarse hit groups tried per frame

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


def coarse_seeds(image, cfg, w32):
    """Coarse stage: (coarse hits (N, 2) px, seeds of the hit groups to try)."""
    s = cfg.scale_factor if cfg.coarse_enabled else 1
    off = s // 2
    hits = np.greater(_coarse_scores(image, s, w32), cfg.score_threshold).view(np.uint8)
    seeds = _group_seeds(hits, off, off, s, _MAX_CANDIDATES)
    if not seeds:
        return NO_POINTS, seeds
    iy, ix = np.nonzero(hits)
    hits_xy = np.empty((iy.size, 2), dtype=np.float64)
    hits_xy[:, 0] = ix * s + off
    hits_xy[:, 1] = iy * s + off
    return hits_xy, seeds


def search_seed(image, roi, cfg):
    """The seed of the largest blob in ``roi``, from a grid of half the coarse step, or
    None."""
    x0, y0, x1, y1 = roi
    s = max(1, cfg.scale_factor // 2)
    o = s // 2
    rows, cols = len(range(y0 + o, y1, s)), len(range(x0 + o, x1, s))
    if rows < 1 or cols < 1:
        return None
    hits = edge_kernels.sampled_mask(image, x0 + o, y0 + o, s, rows, cols, weights64(cfg),
                                     float(cfg.score_threshold))
    seeds = _group_seeds(hits, x0 + o, y0 + o, s, 1)
    return seeds[0] if seeds else None


def clip_roi(search_roi, shape):
    """``search_roi`` (x0, y0, x1, y1), x1/y1 exclusive, as integers clipped to an image of
    ``shape``; ``ValueError`` when it is not four integers or is empty."""
    try:
        x0, y0, x1, y1 = (int(v) for v in search_roi)
    except (TypeError, ValueError):
        raise ValueError(f'search_roi must be (x0, y0, x1, y1) integers, got {search_roi!r}')
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f'search_roi {search_roi!r} is empty: need x0 < x1 and y0 < y1')
    H, W = shape[:2]
    return (min(max(x0, 0), W), min(max(y0, 0), H), min(max(x1, 0), W), min(max(y1, 0), H))
