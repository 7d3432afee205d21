"""Pinhole cameras: intrinsics, lens distortion, pose in the base frame, calibration files.

Pixel coordinates follow OpenCV: the centre of pixel (u, v) is at integer (u, v), u to the right,
v down. A camera's optical frame has x right, y down, z forward (REP 103 optical frame).
Distortion is OpenCV's plumb_bob model (k1, k2, p1, p2, k3).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import yaml

from stewart_vision.geometry.pose import Pose
from stewart_vision.yaml_files import read_yaml_mapping


def plumb_bob(x: np.ndarray, y: np.ndarray, d: np.ndarray, jacobian: bool = False):
    """OpenCV's plumb_bob distortion of normalised coordinates (x/z, y/z): the reference
    formula. ``d`` is (5,) or (N, 5) per point (k1, k2, p1, p2, k3). Its one other copy is
    the numba kernel ``stewart_vision.estimation.multiview_kernels._pixel`` (per point, inside
    the Levenberg-Marquardt loop); test/unit/camera/test_camera_model.py checks that the two agree.

    Returns (xd, yd), and with ``jacobian`` also d(xd, yd)/d(x, y) as an (N, 2, 2) array.
    """
    k1, k2, p1, p2, k3 = np.moveaxis(np.asarray(d, dtype=float), -1, 0)
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if not jacobian:
        return xd, yd
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    jd = np.empty(np.shape(x) + (2, 2))
    jd[..., 0, 0] = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    jd[..., 0, 1] = jd[..., 1, 0] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    jd[..., 1, 1] = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    return xd, yd, jd


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera. ``pose`` maps optical-frame points into the base frame."""

    name: str
    width: int
    height: int
    k: np.ndarray                      # (3, 3)
    d: np.ndarray = None               # (5,) plumb_bob; zeros when omitted
    pose: Pose | None = None           # T_base_optical; None when the extrinsics are unknown

    def __post_init__(self):
        k = np.asarray(self.k, dtype=float).reshape(3, 3)
        d = np.zeros(5) if self.d is None else np.asarray(self.d, dtype=float).ravel()
        if d.size < 5:
            d = np.concatenate([d, np.zeros(5 - d.size)])
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f'camera {self.name}: width and height must be > 0')
        if not (np.all(np.isfinite(k)) and k[0, 0] > 0 and k[1, 1] > 0):
            raise ValueError(f'camera {self.name}: camera matrix needs finite fx, fy > 0')
        object.__setattr__(self, 'k', k)
        object.__setattr__(self, 'd', d[:5])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.d != 0))

    def with_pose(self, pose: Pose) -> 'CameraModel':
        return replace(self, pose=pose)

    # --- projection -------------------------------------------------------------------------
    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply plumb_bob distortion to normalised image coordinates (N, 2)."""
        xd, yd = plumb_bob(xy[..., 0], xy[..., 1], self.d)
        return np.stack([xd, yd], axis=-1)

    def project_optical(self, points: np.ndarray) -> np.ndarray:
        """Optical-frame points (..., 3) to pixels (..., 2), distortion included."""
        points = np.asarray(points, dtype=float)
        xy = points[..., :2] / points[..., 2:3]
        if self.has_distortion:
            xy = self.distort_normalized(xy)
        return xy @ self.k[:2, :2].T + self.k[:2, 2]

    def project(self, points_base: np.ndarray) -> np.ndarray:
        """Base-frame points (..., 3) to pixels (..., 2)."""
        if self.pose is None:
            raise ValueError(f'camera {self.name} has no pose in the base frame: load its '
                             'extrinsics (calibrate_extrinsics) or use the simulated rig')
        return self.project_optical(self.pose.inverse().transform(points_base))

    def undistort_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to undistorted normalised coordinates (x/z, y/z), iterated
        to convergence (OpenCV's undistortPoints with termination criteria)."""
        pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            kinv = np.linalg.inv(self.k)
            return pixels @ kinv[:2, :2].T + kinv[:2, 2]
        import cv2
        out = cv2.undistortPoints(
            pixels.reshape(-1, 1, 2), self.k, self.d, R=np.eye(3), P=np.eye(3),
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
        return out.reshape(-1, 2)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to the pixels an ideal pinhole with the same K would see."""
        pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return pixels.copy()
        return self.undistort_normalized(pixels) @ self.k[:2, :2].T + self.k[:2, 2]

    def distort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Ideal pinhole pixels (N, 2) to distorted pixels; inverse of undistort_pixels."""
        pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return pixels.copy()
        kinv = np.linalg.inv(self.k)
        xy = pixels @ kinv[:2, :2].T + kinv[:2, 2]
        return self.distort_normalized(xy) @ self.k[:2, :2].T + self.k[:2, 2]

    def pixels_to_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to unit rays (N, 3) in the optical frame."""
        ideal = self.undistort_pixels(pixels)
        kinv = np.linalg.inv(self.k)
        rays = np.hstack([ideal, np.ones((len(ideal), 1))]) @ kinv.T
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    # --- sensor_msgs/CameraInfo fields -----------------------------------------------------------
    def projection_matrix(self) -> np.ndarray:
        p = np.zeros((3, 4))
        p[:, :3] = self.k
        return p


# A plumb_bob lens this package accepts: over the image, the radial factor
# 1 + k1 r^2 + k2 r^4 + k3 r^6 stays within these bounds and r * factor keeps increasing (the
# model is invertible there), and the tangential terms are small. k1 = 1e6 or a NaN is refused.
RADIAL_FACTOR_RANGE = (0.25, 4.0)
MAX_TANGENTIAL = 0.5


def camera_info_problem(width, height, k, d) -> str | None:
    """Whether a camera_info's size, camera matrix K (9 numbers, row-major) and plumb_bob
    distortion D (0, 4, 5 or 8 numbers) are usable, and if not why: None when usable, else one
    sentence. The one check every consumer of camera_info (detector, estimator) applies
    before it replaces the camera model it uses."""
    try:
        width, height = int(width), int(height)
        k = np.asarray(k, dtype=float).ravel()
        d = np.asarray(d, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        return f'camera_info is not numeric: {exc}'
    if width <= 0 or height <= 0:
        return f'camera_info size {width}x{height} is not positive'
    if k.size != 9 or not np.all(np.isfinite(k)):
        return f'camera_info K must be 9 finite numbers, got {k.tolist()}'
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if not (fx > 0 and fy > 0 and k[8] == 1.0):
        return f'camera_info K needs fx, fy > 0 and K[2,2] = 1, got {k.tolist()}'
    if not (-width <= cx <= 2 * width and -height <= cy <= 2 * height):
        return f'camera_info principal point ({cx:g}, {cy:g}) is far outside the image'
    if d.size not in (0, 4, 5, 8):
        return f'camera_info D must have 0, 4, 5 or 8 coefficients, got {d.size}'
    if not np.all(np.isfinite(d)):
        return f'camera_info D is not finite: {d.tolist()}'
    if d.size == 0 or not np.any(d):
        return None
    c = np.zeros(5)
    c[:min(5, d.size)] = d[:5]
    k1, k2, p1, p2, k3 = c
    if max(abs(p1), abs(p2)) > MAX_TANGENTIAL:
        return f'camera_info tangential distortion p1, p2 = {p1:g}, {p2:g} is implausible'
    corners_x = (np.array([0.0, width - 1.0]) - cx) / fx
    corners_y = (np.array([0.0, height - 1.0]) - cy) / fy
    r_max = float(np.sqrt(np.max(corners_x ** 2) + np.max(corners_y ** 2)))
    r = np.linspace(0.0, r_max, 256)
    r2 = r * r
    factor = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    lo, hi = RADIAL_FACTOR_RANGE
    if factor.min() < lo or factor.max() > hi:
        return (f'camera_info radial distortion (k1, k2, k3) = ({k1:g}, {k2:g}, {k3:g}) scales '
                f'the image radius by {factor.min():.3g}..{factor.max():.3g} (allowed {lo:g}..'
                f'{hi:g}): not a plumb_bob lens this image can have')
    if np.any(np.diff(r * factor) <= 0):
        return (f'camera_info radial distortion (k1, k2, k3) = ({k1:g}, {k2:g}, {k3:g}) folds '
                'the image over (not invertible inside the image)')
    return None


# MuJoCo cameras look down their -z with +y up; the optical frame looks down +z with +y down:
# a half turn about x. This is the only place the turn is written.
MUJOCO_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


def optical_pose_from_mujoco(camera_position: np.ndarray, camera_xmat: np.ndarray) -> Pose:
    """T_base_optical from a MuJoCo camera's world position and orientation (data.cam_xmat)."""
    return Pose.from_matrix(np.asarray(camera_xmat).reshape(3, 3) @ MUJOCO_TO_OPTICAL,
                            camera_position)


def intrinsics_from_fovy(width: int, height: int, fovy_rad: float) -> np.ndarray:
    """K of a centred pinhole camera with square pixels: f = (H/2)/tan(fovy/2), c = ((W-1)/2,
    (H-1)/2) (OpenCV pixel centres), which is how MuJoCo renders its cameras."""
    f = (height / 2.0) / np.tan(fovy_rad / 2.0)
    return np.array([[f, 0, (width - 1) / 2.0], [0, f, (height - 1) / 2.0], [0, 0, 1]])


# --- camera_calibration_parsers YAML ------------------------------------------------------------
def _matrix(rows: int, cols: int, data) -> dict:
    return {'rows': rows, 'cols': cols, 'data': [float(v) for v in np.ravel(data)]}


def camera_info_to_yaml(camera: CameraModel) -> str:
    """The camera_calibration_parsers YAML text (what camera_calibration writes)."""
    doc = {
        'image_width': int(camera.width), 'image_height': int(camera.height),
        'camera_name': camera.name,
        'camera_matrix': _matrix(3, 3, camera.k),
        'distortion_model': 'plumb_bob',
        'distortion_coefficients': _matrix(1, 5, camera.d),
        'rectification_matrix': _matrix(3, 3, np.eye(3)),
        'projection_matrix': _matrix(3, 4, camera.projection_matrix()),
    }
    return yaml.safe_dump(doc, sort_keys=False)


def camera_from_info_fields(name: str, width: int, height: int, k, d,
                            pose: Pose | None = None) -> CameraModel:
    """The CameraModel of a sensor_msgs/CameraInfo's fields (K row-major, D: its first five
    coefficients, none: zeros), from rclpy's message or a bag's (rosbags) alike."""
    d = list(d)[:5] if len(d) else [0.0] * 5
    return CameraModel(name, int(width), int(height), np.array(k, dtype=float).reshape(3, 3),
                       np.array(d, dtype=float), pose)


def load_camera_info(path: str, name: str | None = None) -> CameraModel:
    """Read a camera_calibration_parsers YAML file; raises ValueError saying what is wrong."""
    doc = read_yaml_mapping(path, 'camera calibration')
    try:
        k = np.array(doc['camera_matrix']['data'], dtype=float).reshape(3, 3)
        model = doc.get('distortion_model', 'plumb_bob')
        if model not in ('plumb_bob', 'rational_polynomial'):
            raise ValueError(f'distortion model {model!r} is not supported (use plumb_bob)')
        d = np.array(doc.get('distortion_coefficients', {}).get('data', [0] * 5), dtype=float)
        return CameraModel(name or doc.get('camera_name', 'camera'), int(doc['image_width']),
                           int(doc['image_height']), k, d[:5])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f'{path!r} is not a camera_calibration_parsers YAML file: {exc}') from exc


def save_camera_info(camera: CameraModel, path: str) -> None:
    with open(path, 'w', encoding='utf-8') as f:
        f.write(camera_info_to_yaml(camera))


# --- extrinsics YAML (what calibrate_extrinsics writes and the estimator loads) ---------------
def extrinsics_to_yaml(poses: dict[str, Pose], parent_frame: str = 'base_link') -> str:
    doc = {name: {'parent_frame': parent_frame, 'child_frame': f'{name}_optical_frame',
                  'translation_m': [float(v) for v in pose.position],
                  'rotation_xyzw': [float(v) for v in pose.quaternion]}
           for name, pose in poses.items()}
    return yaml.safe_dump(doc, sort_keys=True)


def load_extrinsics(path: str) -> dict[str, Pose]:
    """Camera poses (T_base_optical) by camera name from an extrinsics YAML."""
    doc = read_yaml_mapping(path, 'camera extrinsics')
    try:
        return {name: Pose(v['translation_m'], v['rotation_xyzw']) for name, v in doc.items()}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f'{path!r} is not a stewart_vision extrinsics YAML: {exc}') from exc
