"""The estimation data contract: what a camera contributes (a marker measurement), what an
estimator returns (a pose estimate), the estimator protocol, and the one conversion from a
detection (or a bare corner quadrilateral) to a measurement, used by the calibration tools and
the running estimator alike.

Pixel coordinates are those of the raw (distorted) image. With a lens the area and centroid are
those of the undistorted quadrilateral (the centroid mapped back to raw pixels), exactly what the
detector publishes, so calibration and runtime read the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stewart_vision.camera.model import CameraModel
from stewart_vision.geometry.kinematics import LegSolution
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.polygon import polygon_area_centroid, signed_area_centroid
from stewart_vision.geometry.pose import Pose


@dataclass(frozen=True)
class MarkerMeasurement:
    """One camera's view of its marker, in pixel coordinates of the raw (distorted) image."""

    camera: str
    corners: np.ndarray | None   # (4, 2) px, or None when not found
    centroid: np.ndarray | None  # (2,) px
    area: float                  # px^2

    @property
    def found(self) -> bool:
        return self.corners is not None


@dataclass(frozen=True)
class PoseEstimate:
    pose: Pose | None
    covariance: np.ndarray | None   # (6, 6) over [x, y, z, rot_x, rot_y, rot_z], base axes
    valid: bool
    reason: str                     # why rejected ('' when valid)
    rms_residual_px: float
    iterations: int
    # The pose's inverse kinematics when the estimator computed it (its workspace check), so
    # that the leg lengths are computed once per pose; None otherwise.
    legs: LegSolution | None = None


class PoseEstimator(Protocol):
    def estimate(self, measurements: dict[str, MarkerMeasurement]) -> PoseEstimate: ...

    def reset(self) -> None: ...


def rejected(reason: str, rms: float = float('nan'), iterations: int = 0) -> PoseEstimate:
    return PoseEstimate(None, None, False, reason, float(rms), int(iterations))


def measurement_from_corners(camera: str, corners: np.ndarray | None,
                             lens: CameraModel | None = None) -> MarkerMeasurement:
    """The one conversion of a marker's four raw-image corners (px) into a measurement.

    Area and centroid are those of the corner quadrilateral; with a ``lens`` that has
    distortion, those of the undistorted quadrilateral (the centroid mapped back to raw pixels),
    which is what the detector publishes on ``marker_centroid``. Calibration and runtime both
    call this, so they read the same area for the same corners.
    """
    if corners is None:
        return MarkerMeasurement(camera, None, None, 0.0)
    corners = np.asarray(corners, dtype=float).reshape(4, 2)
    if lens is not None and getattr(lens, 'has_distortion', True):
        area, centre = polygon_area_centroid(lens.undistort_pixels(corners))
        centroid = lens.distort_pixels(centre[None])[0]
    else:
        area, centroid = polygon_area_centroid(corners)
    return MarkerMeasurement(camera, corners, centroid, area)


def measurement_from_detection(camera: str, detection,
                               lens: CameraModel | None = None) -> MarkerMeasurement:
    """A measurement from a detector result (duck-typed: ``found``, ``corners``), through
    :func:`measurement_from_corners` with the lens the detection was made through."""
    found = detection is not None and getattr(detection, 'found', False) and \
        getattr(detection, 'corners', None) is not None
    return measurement_from_corners(camera, detection.corners if found else None, lens)


def synthetic_measurements(platform: Platform, cameras: dict[str, CameraModel], pose: Pose,
                           noise_px: float = 0.0, rng: np.random.Generator | None = None,
                           ) -> dict[str, MarkerMeasurement]:
    """Measurements from projecting the true marker corners of ``pose`` (plus Gaussian noise).

    Corners are given in the detector's order (clockwise on screen) but not necessarily starting
    at the same corner; area and centroid are those of the projected quadrilateral.
    """
    corners_base = platform.marker_corners_base(pose)
    out = {}
    for index, name in enumerate(platform.cameras.names):
        if name not in cameras:
            continue
        px = cameras[name].project(corners_base[index])
        if noise_px > 0:
            px = px + (rng or np.random.default_rng()).normal(0.0, noise_px, px.shape)
        # Order them clockwise on screen (image v down) as the detector does; the model corners
        # run counter-clockwise about the plate normal, which a downward camera sees reversed.
        if signed_area(px) < 0:
            px = px[::-1]
        out[name] = measurement_from_corners(name, px)
    return out


def signed_area(p: np.ndarray) -> float:
    """Positive when the polygon runs clockwise on screen (image v axis down)."""
    return signed_area_centroid(p)[0]
