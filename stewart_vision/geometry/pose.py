"""Rigid poses: a position in metres and a unit quaternion, with REP 103 roll/pitch/yaw helpers.

Roll/pitch/yaw go through scipy's Rotation. The four conversions on the estimator's hot path
(quaternion <-> matrix, rotation vector <-> matrix) are written here once, by hand: scipy 1.17
builds a Rotation in 50-200 us here, 5-15x these, and a frame set makes dozens of them;
test/unit/geometry/test_kinematics.py holds each to scipy's result.

Quaternions are stored in ROS order (x, y, z, w). Roll, pitch and yaw are fixed-axis rotations
about x, y, z applied in that order, so R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (REP 103).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import math

import numpy as np
from scipy.spatial.transform import Rotation


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions (x, y, z, w), shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    if q.ndim == 1:         # one quaternion: the same products on floats, ~5x quicker
        x, y, z, w = q.tolist()
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) with w >= 0 from one rotation matrix (3, 3) (Shepperd's
    method). The branch arithmetic runs on floats, in the order numpy's would (the trace
    summed left to right, as np.trace does)."""
    m = np.asarray(r, dtype=float).tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = m
    trace = r00 + r11 + r22
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4]
    else:
        diag = [r00, r11, r22]
        i = int(np.argmax(diag))          # the first of the largest, or of a NaN
        j, k = (i + 1) % 3, (i + 2) % 3
        radicand = 1.0 + m[i][i] - m[j][j] - m[k][k]
        s = 2.0 * math.sqrt(radicand) if radicand >= 0 else math.nan   # np.sqrt's NaN
        q = [0.0, 0.0, 0.0, (m[k][j] - m[j][k]) / s]
        q[i] = s / 4
        q[j] = (m[j][i] + m[i][j]) / s
        q[k] = (m[k][i] + m[i][k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll); angles in radians (fixed axes x, y, z)."""
    return Rotation.from_euler('xyz', [roll, pitch, yaw]).as_matrix()


def matrix_to_rpy(r: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (radians) of a rotation matrix; the inverse of rpy_to_matrix."""
    return Rotation.from_matrix(np.asarray(r, dtype=float)).as_euler('xyz')


def rotation_vector_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (the one copy): rotation of angle |v| (radians) about v."""
    v = np.asarray(v, dtype=float)
    angle = np.linalg.norm(v)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    if angle < 1e-12:
        return np.eye(3) + k
    k /= angle
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def matrix_to_rotation_vector(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians) of a rotation matrix."""
    q = matrix_to_quaternion(r)
    s = np.linalg.norm(q[:3])
    if s < 1e-12:
        return 2.0 * q[:3]
    return q[:3] / s * 2.0 * np.arctan2(s, q[3])


@dataclass(frozen=True)
class Pose:
    """A rigid transform: maps points of a child frame into a parent frame (metres)."""

    position: np.ndarray
    quaternion: np.ndarray = None  # (x, y, z, w); identity when omitted

    def __post_init__(self):
        p = np.asarray(self.position, dtype=float).reshape(3)
        q = (np.array([0.0, 0.0, 0.0, 1.0]) if self.quaternion is None
             else np.asarray(self.quaternion, dtype=float).reshape(4))
        norm2 = float(q @ q)            # a few times quicker than np.linalg.norm on 4 values
        if not (np.isfinite(p).all() and math.isfinite(norm2) and norm2 > 0):
            raise ValueError(f'Pose needs a finite position and a non-zero quaternion, got '
                             f'{p}, {q}')
        object.__setattr__(self, 'position', p)
        object.__setattr__(self, 'quaternion', q / math.sqrt(norm2))

    @staticmethod
    def from_matrix(rotation: np.ndarray, position) -> 'Pose':
        return Pose(position, matrix_to_quaternion(rotation))

    @staticmethod
    def from_rpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> 'Pose':
        return Pose.from_matrix(rpy_to_matrix(roll, pitch, yaw), [x, y, z])

    @functools.cached_property
    def rotation(self) -> np.ndarray:
        """The rotation matrix (3, 3), computed once per pose; read-only."""
        r = quaternion_to_matrix(self.quaternion)
        r.flags.writeable = False
        return r

    def rpy(self) -> np.ndarray:
        return matrix_to_rpy(self.rotation)

    def transform(self, points: np.ndarray) -> np.ndarray:
        """Child-frame points (..., 3) to parent-frame points."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.position

    def compose(self, other: 'Pose') -> 'Pose':
        """self * other: other's child frame expressed in self's parent frame."""
        return Pose.from_matrix(self.rotation @ other.rotation, self.transform(other.position))

    def inverse(self) -> 'Pose':
        rt = self.rotation.T
        return Pose.from_matrix(rt, -rt @ self.position)

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.position
        return m

    def distance_to(self, other: 'Pose') -> tuple[float, float]:
        """(translation distance in m, rotation angle in rad) between two poses."""
        dr = self.rotation.T @ other.rotation
        angle = np.linalg.norm(matrix_to_rotation_vector(dr))
        return float(np.linalg.norm(self.position - other.position)), float(angle)
