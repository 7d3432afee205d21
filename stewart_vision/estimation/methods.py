"""The pose-estimation method table, by name (like apriltag_ros' family table)."""

from __future__ import annotations

from typing import Callable

from stewart_vision.camera.model import CameraModel
from stewart_vision.estimation.multiview import MultiviewEstimator
from stewart_vision.estimation.paper import PaperMethodEstimator
from stewart_vision.estimation.types import PoseEstimator
from stewart_vision.geometry.platform import Platform


def _make_multiview(platform: Platform, cameras: dict[str, CameraModel], **params):
    """MultiviewEstimator(platform, cameras, **MultiviewConfig fields)."""
    return MultiviewEstimator(platform, cameras, **params)


def _make_paper(platform: Platform, cameras: dict[str, CameraModel] | None = None, **params):
    """PaperMethodEstimator: ``calibration`` or ``paper_calibration_file`` (the pose_estimator
    node derives one from the camera models without a file:
    stewart_vision.calibration.paper.nominal_paper_calibration)."""
    return PaperMethodEstimator(platform, cameras=cameras, **params)


METHODS: dict[str, Callable[..., PoseEstimator]] = {
    'multiview': _make_multiview,
    'paper': _make_paper,
}
DEFAULT_METHOD = 'multiview'


def make_estimator(method: str, platform: Platform, cameras: dict[str, CameraModel] | None,
                   **params) -> PoseEstimator:
    """``METHODS[method](platform, cameras, **params)`` with a helpful error for unknown names."""
    if method not in METHODS:
        raise ValueError(f'unknown pose estimation method {method!r}; choose one of '
                         f'{sorted(METHODS)}')
    return METHODS[method](platform, cameras, **params)
