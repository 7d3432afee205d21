"""The platform description: joints, legs, markers, camera layout and motion envelope.

One YAML file (``stewart_vision/data/platform.yaml``) is the single source of truth; the MuJoCo
model, the pose estimators and the inverse kinematics are all built from the :class:`Platform`
loaded here.
Frames: the base frame has its origin at the centre of the lower joints' plane, z up (REP 103);
the plate frame has its origin at the centre of the upper joints' plane, z along the plate normal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os

import numpy as np

from stewart_vision.geometry.pose import Pose
from stewart_vision.yaml_files import read_yaml_mapping

UPPER_JOINT_NAMES = ('A', 'B', 'C')
LEG_NAMES = tuple(f'leg_{i}' for i in range(1, 7))
# Legs 1,2 meet at A; 3,4 at B; 5,6 at C.
LEG_TO_UPPER_JOINT = (0, 0, 1, 1, 2, 2)


def default_platform_file() -> str:
    """Path of the shipped platform description, package data of ``stewart_vision``
    (``stewart_vision/data/platform.yaml``; a colcon install also copies it to
    ``share/stewart_vision/config/platform.yaml``)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return os.path.join(package, 'data', 'platform.yaml')


@dataclass(frozen=True)
class Envelope:
    """Motion envelope about home: +-translation_m on x, y, z; +-rotation_rad on r, p, y."""

    translation_m: float
    rotation_rad: float

    def sample(self, rng: np.random.Generator, home: Pose, n: int,
               fraction: float = 1.0) -> list[Pose]:
        """n poses drawn uniformly inside (a fraction of) the envelope about home."""
        t = rng.uniform(-1, 1, (n, 3)) * self.translation_m * fraction
        a = rng.uniform(-1, 1, (n, 3)) * self.rotation_rad * fraction
        return [Pose.from_matrix(home.rotation @ Pose.from_rpy(0, 0, 0, *ai).rotation,
                                 home.position + ti) for ti, ai in zip(t, a)]


@dataclass(frozen=True)
class CameraLayout:
    """Where the three cameras are meant to be: on the marker normals at the home pose."""

    names: tuple[str, ...]
    height_above_marker_m: float
    fovy_rad: float            # 0: choose from the envelope
    margin_px_fraction: float


@dataclass(frozen=True)
class Platform:
    """A 3x3 Stewart platform. Arrays are in metres; index i of leg arrays is leg i+1."""

    upper_joints_plate: np.ndarray       # (3, 3) A, B, C in the plate frame
    lower_joints_base: np.ndarray        # (6, 3) in the base frame
    home_height_m: float
    upper_joint_height_m: np.ndarray     # (6,)
    lower_joint_height_m: np.ndarray     # (6,)
    motor_min_length_m: np.ndarray       # (6,)
    stroke_m: tuple[float, float]
    plate_radius_m: float
    plate_mass_kg: float
    marker_side_m: float
    marker_height_m: float
    marker_yaw_rad: float
    marker_rgb: tuple[float, float, float]
    plate_rgb: tuple[float, float, float]
    cameras: CameraLayout
    envelope: Envelope
    source: str = field(default='', compare=False)

    @property
    def leg_offsets_m(self) -> np.ndarray:
        """Fixed part of each joint-to-joint distance: L_i = offset_i + Lb_i (eqs. 17-22)."""
        return self.upper_joint_height_m + self.lower_joint_height_m + self.motor_min_length_m

    @property
    def home_pose(self) -> Pose:
        return Pose([0.0, 0.0, self.home_height_m])

    @property
    def upper_joints_per_leg(self) -> np.ndarray:
        """(6, 3) the upper joint of each leg, in the plate frame."""
        return self.upper_joints_plate[list(LEG_TO_UPPER_JOINT)]

    def marker_centres_plate(self) -> np.ndarray:
        """(3, 3) centres of the marker top surfaces in the plate frame."""
        c = self.upper_joints_plate.copy()
        c[:, 2] += self.marker_height_m
        return c

    def marker_rotations_plate(self) -> np.ndarray:
        """(3, 3, 3) orientation of each marker in the plate frame: x along the square's edge."""
        out = []
        for joint in self.upper_joints_plate:
            yaw = np.arctan2(joint[1], joint[0]) + self.marker_yaw_rad
            out.append(Pose.from_rpy(0, 0, 0, 0, 0, yaw).rotation)
        return np.array(out)

    def marker_corners_plate(self) -> np.ndarray:
        """(3, 4, 3) the four corners of each marker's top face in the plate frame.

        Corners go counter-clockwise about the plate normal, starting at (-s/2, -s/2) in the
        marker's own axes.
        """
        h = self.marker_side_m / 2
        local = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
        return np.einsum('mij,kj->mki', self.marker_rotations_plate(), local) + \
            self.marker_centres_plate()[:, None, :]

    def marker_corners_base(self, pose: Pose) -> np.ndarray:
        """(3, 4, 3) marker corners in the base frame for a plate pose."""
        return pose.transform(self.marker_corners_plate())


def _leg_array(value, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (6,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f'platform.{name} must be six non-negative lengths in m, got {value}')
    return arr


def platform_from_dict(d: dict, source: str = '') -> Platform:
    """Build a Platform from the parsed YAML (see data/platform.yaml for the fields)."""
    try:
        p, m, c, e = d['platform'], d['marker'], d['cameras'], d['envelope']
        lp = float(p['upper_joint_radius_m'])
        phase = float(p['upper_joint_phase_rad'])
        rb = float(p['lower_joint_radius_m'])
        spread = float(p['lower_joint_half_spread_rad'])
        radii = {'upper_joint_radius_m': lp, 'lower_joint_radius_m': rb}
        bad = [f'platform.{k} must be a length > 0 in m, got {v!r}' for k, v in radii.items()
               if not (np.isfinite(v) and v > 0)]
        upper_angles = phase + np.arange(3) * 2 * np.pi / 3
        upper = np.stack([lp * np.cos(upper_angles), lp * np.sin(upper_angles),
                          np.zeros(3)], axis=1)
        lower_angles = np.repeat(upper_angles, 2) + np.tile([-spread, spread], 3)
        lower = np.stack([rb * np.cos(lower_angles), rb * np.sin(lower_angles),
                          np.zeros(6)], axis=1)
        stroke = tuple(float(v) for v in p['stroke_m'])
        plat = Platform(
            upper_joints_plate=upper, lower_joints_base=lower,
            home_height_m=float(p['home_height_m']),
            upper_joint_height_m=_leg_array(p['upper_joint_height_m'], 'upper_joint_height_m'),
            lower_joint_height_m=_leg_array(p['lower_joint_height_m'], 'lower_joint_height_m'),
            motor_min_length_m=_leg_array(p['motor_min_length_m'], 'motor_min_length_m'),
            stroke_m=stroke, plate_radius_m=float(p['plate_radius_m']),
            plate_mass_kg=float(p['plate_mass_kg']),
            marker_side_m=float(m['side_m']), marker_height_m=float(m['height_m']),
            marker_yaw_rad=float(m['yaw_rad']),
            marker_rgb=tuple(float(v) for v in m['rgb']),
            plate_rgb=tuple(float(v) for v in m['plate_rgb']),
            cameras=CameraLayout(tuple(c['names']), float(c['height_above_marker_m']),
                                 float(c['fovy_rad']), float(c['margin_px_fraction'])),
            envelope=Envelope(float(e['translation_m']), float(e['rotation_rad'])),
            source=source)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'invalid platform description {source or "(dict)"}: {exc!r}; '
                         'see stewart_vision/data/platform.yaml for the expected fields') from exc
    if bad:
        raise ValueError(f'invalid platform description {source or "(dict)"}: ' + '; '.join(bad))
    _validate(plat)
    return plat


def _validate(p: Platform) -> None:
    problems = []
    if not 0 < p.upper_joints_plate[0, 0] ** 2 + p.upper_joints_plate[0, 1] ** 2:
        problems.append('upper_joint_radius_m must be > 0')
    if not p.home_height_m > 0:
        problems.append('home_height_m must be > 0')
    if not (len(p.stroke_m) == 2 and 0 <= p.stroke_m[0] < p.stroke_m[1]):
        problems.append(f'stroke_m must be [min, max] with 0 <= min < max, got {p.stroke_m}')
    if not p.marker_side_m > 0:
        problems.append('marker.side_m must be > 0')
    if len(p.cameras.names) != 3 or len(set(p.cameras.names)) != 3:
        problems.append('cameras.names must be three distinct names (for A, B, C)')
    if not p.cameras.height_above_marker_m > 0:
        problems.append('cameras.height_above_marker_m must be > 0')
    if not 0 <= p.cameras.fovy_rad < np.pi:
        problems.append('cameras.fovy_rad must be in [0, pi) (0 = automatic)')
    if not (p.envelope.translation_m >= 0 and 0 <= p.envelope.rotation_rad < 0.5):
        problems.append('envelope: translation_m >= 0 and 0 <= rotation_rad < 0.5')
    if problems:
        raise ValueError(f'invalid platform description {p.source}: ' + '; '.join(problems))


def load_platform(path: str | None = None) -> Platform:
    """Load a platform description YAML (default: the shipped one)."""
    path = path or default_platform_file()
    return platform_from_dict(read_yaml_mapping(path, 'platform description'), source=path)
