"""The designed camera rig: three cameras on the marker normals, looking straight down.

This is the nominal layout that the MuJoCo model renders from and that the estimator uses when
no calibrated extrinsics are given. Real rigs are measured with ``calibrate_extrinsics``.
"""

from __future__ import annotations

import itertools

import numpy as np

from stewart_vision.camera.model import CameraModel, intrinsics_from_fovy
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose


def nominal_camera_poses(platform: Platform) -> dict[str, Pose]:
    """T_base_optical of each camera: above its marker at home, optical z down, image up
    (optical -y) pointing radially outward."""
    centres = platform.home_pose.transform(platform.marker_centres_plate())
    poses = {}
    for name, centre in zip(platform.cameras.names, centres):
        radial = np.array([centre[0], centre[1], 0.0])
        radial /= np.linalg.norm(radial)
        z = np.array([0.0, 0.0, -1.0])
        y = -radial
        x = np.cross(y, z)
        position = centre + np.array([0.0, 0.0, platform.cameras.height_above_marker_m])
        poses[name] = Pose.from_matrix(np.column_stack([x, y, z]), position)
    return poses


def envelope_extremes(platform: Platform) -> list[Pose]:
    """The 2^6 corner poses of the motion envelope."""
    t, a = platform.envelope.translation_m, platform.envelope.rotation_rad
    home = platform.home_pose
    out = []
    for s in itertools.product((-1.0, 1.0), repeat=6):
        out.append(Pose.from_rpy(*(home.position + t * np.array(s[:3])),
                                 *(a * np.array(s[3:]))))
    return out


def required_fovy(platform: Platform, width: int, height: int) -> float:
    """Smallest vertical field of view (rad) that keeps every marker corner in its camera's image
    over the envelope's extremes, with margin_px_fraction of the image to spare."""
    margin = 1.0 - 2.0 * platform.cameras.margin_px_fraction
    need = 0.0
    poses = nominal_camera_poses(platform)
    extremes = envelope_extremes(platform)
    for index, name in enumerate(platform.cameras.names):
        optical = poses[name].inverse()
        for pose in extremes:
            pts = optical.transform(platform.marker_corners_base(pose)[index])
            xn, yn = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
            need = max(need, np.max(np.abs(yn)) / margin,
                       np.max(np.abs(xn)) * height / width / margin)
    return float(2.0 * np.arctan(need))


def camera_fovy(platform: Platform, width: int, height: int) -> float:
    """The configured fovy, or the required one when the configuration says 0 (automatic)."""
    return platform.cameras.fovy_rad or required_fovy(platform, width, height)


def nominal_cameras(platform: Platform, width: int, height: int) -> dict[str, CameraModel]:
    """The rig's cameras: exact pinhole intrinsics for width x height and nominal poses."""
    fovy = camera_fovy(platform, width, height)
    k = intrinsics_from_fovy(width, height, fovy)
    return {name: CameraModel(name, width, height, k, None, pose)
            for name, pose in nominal_camera_poses(platform).items()}
