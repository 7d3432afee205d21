"""The detector's contract: its configuration (:class:`DetectorConfig`, checked by
``validate``), the image it takes (``check_image``), its result (:class:`MarkerDetection`
with a :class:`DetectionStatus`), and the config's weights in the dtypes the stages use.

The conventions of the result (pixel coordinates, corner order, area, lens) are those of
:mod:`stewart_vision.detection.detector`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import Optional, Tuple

import numpy as np

from stewart_vision.ranges import check_ranges, ranged

__all__ = ['DARK_MARKER_EDGE_WEIGHTS', 'DetectionStatus', 'DetectorConfig', 'MarkerDetection']


# Minus BT.601 luma: the edge signal of a marker darker than its surround.
DARK_MARKER_EDGE_WEIGHTS = (-0.299, -0.587, -0.114)


class DetectionStatus(enum.Enum):
    FOUND = 'found'
    NOT_FOUND = 'not_found'
    CUT_BY_BORDER = 'cut_by_border'
    NOT_SQUARE = 'not_square'


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
    scale_factor: int = ranged(
        30, ge=1, le=200, unit='px', doc='Coarse scan step (the paper\'s scale factor)',
        hint='use e.g. 30 for ~150 px markers, or at most about a third of the marker side')
    colour_weights: Tuple[float, float, float] = (-0.5, 1.0, -0.5)
    score_threshold: float = ranged(
        40.0, gt=0.0, le=255.0, unit='grey levels', doc='Marker colour score threshold',
        hint='about half the marker score, e.g. 40 grey levels')
    min_area_px: float = ranged(200.0, ge=1.0, unit='px^2', doc='Smallest marker area accepted',
                                hint='e.g. 200')
    roi_margin_px: int = ranged(
        8, ge=0, le=500, unit='px', doc='Margin around the measured marker of its ROI (the '
        'overlay; plus scale_factor: the region searched first in the next frame)',
        hint='e.g. 8')
    max_side_ratio: float = ranged(1.5, gt=1.0, hint='e.g. 1.5 accepts moderate perspective',
                                   doc='Largest ratio of opposite sides, or of the diagonals')
    coarse_enabled: bool = True
    # The signal whose edges are fitted, as weights of R, G, B, larger inside the marker than
    # around it: the darkness (minus BT.601 luma) of a dark marker on a light plate, which a
    # webcam keeps at full resolution; None: the colour score.
    edge_weights: Optional[Tuple[float, float, float]] = DARK_MARKER_EDGE_WEIGHTS
    jpeg_quality: int = ranged(
        0, ge=0, le=100, doc='JPEG quality of the frames (an MJPEG webcam\'s); 0: not JPEG. '
        'Above 0 the corners are refined by the compression-aware fit',
        hint='0 for rgb8 and yuyv frames; for MJPEG the quality the camera encodes at, e.g. '
        '80 (a V4L2 camera node logs it)')

    def validate(self) -> None:
        """Raise ``ValueError`` with a fix-it message if a value is unusable: a field outside
        its declared range, or weights that are not three finite numbers, not all zero."""
        check_ranges(self)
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
        if not isinstance(self.coarse_enabled, (bool, np.bool_)):
            raise ValueError(f'coarse_enabled must be True or False (got '
                             f'{self.coarse_enabled!r})')


# No points: an empty, read-only (0, 2) array; no edge points on any of the four sides.
NO_POINTS = np.zeros((0, 2), dtype=np.float64)
NO_POINTS.setflags(write=False)
NO_EDGES = (NO_POINTS, NO_POINTS, NO_POINTS, NO_POINTS)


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


def failed(status, message, roi, hits, edges=NO_EDGES) -> MarkerDetection:
    """A result that is not FOUND: ``status`` and ``message``, no corners, centroid or area."""
    return MarkerDetection(status, None, None, float('nan'), roi, hits, edges, message)


def check_image(image) -> None:
    """Raise ``ValueError`` with a fix-it message unless ``image`` is an (H, W, 3) uint8
    numpy array with H, W >= 1."""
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


@functools.lru_cache(maxsize=32)
def _validated_weights_cached(cfg):
    cfg.validate()
    return np.asarray(cfg.colour_weights, dtype=np.float32)


@functools.lru_cache(maxsize=32)
def _weights64_cached(weights):
    return np.asarray(weights, dtype=np.float64)


def _as64(weights):
    try:
        return _weights64_cached(tuple(weights))
    except TypeError:
        return np.asarray(weights, dtype=np.float64)


def weights64(cfg):
    """The config's colour weights as float64 (what the compiled kernels take)."""
    return _as64(cfg.colour_weights)


def edge_weights64(cfg):
    """The weights of the signal whose edges are fitted, as float64."""
    return _as64(cfg.colour_weights if cfg.edge_weights is None else cfg.edge_weights)


def validated_weights(cfg):
    """Validate the config (once per distinct config); its colour weights as float32."""
    try:
        return _validated_weights_cached(cfg)
    except TypeError:               # unhashable field values (e.g. a list): no caching
        cfg.validate()
        return np.asarray(cfg.colour_weights, dtype=np.float32)
