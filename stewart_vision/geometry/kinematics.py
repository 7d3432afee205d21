"""Inverse and forward kinematics of the 3x3 Stewart platform (paper section 2.3.2).

Lengths are in metres. ``L`` is the joint-to-joint distance of each leg (eqs. 11-16);
``Lb = L - upper_joint_height - lower_joint_height - motor_min_length`` is the leg extension
(eqs. 17-22), the number a leg controller takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose, rotation_vector_to_matrix


@dataclass(frozen=True)
class LegSolution:
    """Inverse kinematics of one or many poses; arrays have shape (N, 6)."""

    lengths_m: np.ndarray      # joint-to-joint distances L1..L6
    extensions_m: np.ndarray   # leg extensions Lb1..Lb6
    within_stroke: np.ndarray  # bool, per leg

    @property
    def reachable(self) -> np.ndarray:
        """(N,) True where every leg is inside its stroke."""
        return np.all(self.within_stroke, axis=-1)


def upper_joints_base(platform: Platform, positions: np.ndarray,
                      rotations: np.ndarray) -> np.ndarray:
    """(N, 6, 3) upper joint of each leg in the base frame, for N plate poses."""
    return np.einsum('nij,kj->nki', rotations, platform.upper_joints_per_leg) + \
        positions[:, None, :]


def inverse_kinematics_arrays(platform: Platform, positions: np.ndarray,
                              rotations: np.ndarray) -> LegSolution:
    """Vectorised IK: positions (N, 3) in m, rotations (N, 3, 3) plate-to-base."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    legs = upper_joints_base(platform, positions, rotations) - platform.lower_joints_base
    lengths = np.linalg.norm(legs, axis=-1)
    extensions = lengths - platform.leg_offsets_m
    lo, hi = platform.stroke_m
    within = (extensions >= lo) & (extensions <= hi)
    return LegSolution(lengths, extensions, within)


def inverse_kinematics(platform: Platform, poses: Pose | list[Pose]) -> LegSolution:
    """IK of one pose (arrays of shape (1, 6)) or a list of poses (N, 6)."""
    poses = [poses] if isinstance(poses, Pose) else list(poses)
    return inverse_kinematics_arrays(platform, np.array([p.position for p in poses]),
                                     np.array([p.rotation for p in poses]))


def leg_jacobian(platform: Platform, pose: Pose) -> np.ndarray:
    """(6, 6) d L / d [position, rotation] with the rotation perturbed in the base frame."""
    r = pose.rotation
    arm = platform.upper_joints_per_leg @ r.T                    # R a_i
    leg = arm + pose.position - platform.lower_joints_base
    u = leg / np.linalg.norm(leg, axis=1, keepdims=True)
    out = np.empty((6, 6))
    out[:, :3] = u
    a0, a1, a2 = arm.T                  # arm x u, the products of np.cross, written out
    u0, u1, u2 = u.T
    out[:, 3] = a1 * u2 - a2 * u1
    out[:, 4] = a2 * u0 - a0 * u2
    out[:, 5] = a0 * u1 - a1 * u0
    return out


def leg_velocities(platform: Platform, pose: Pose, linear_mps, angular_radps) -> np.ndarray:
    """(6,) extension rates dLb_i/dt (m/s) of the legs of a plate at ``pose`` moving with the
    twist (``linear_mps``: velocity of the plate origin, ``angular_radps``: angular velocity,
    both in base axes): for the unit vector u_i from lower to upper joint and the upper joint
    at r_i = R a_i from the plate origin, dL_i/dt = u_i . (v + w x r_i), which is
    :func:`leg_jacobian` times (v, w) (Lb differs from L by a constant). Raises ValueError for
    a twist that is not finite."""
    twist = np.concatenate([np.asarray(linear_mps, dtype=float).reshape(3),
                            np.asarray(angular_radps, dtype=float).reshape(3)])
    if not np.isfinite(twist).all():
        raise ValueError(f'twist is not finite: {twist.tolist()}')
    return leg_jacobian(platform, pose) @ twist


@dataclass(frozen=True)
class ForwardKinematicsResult:
    pose: Pose | None          # None when it did not converge
    converged: bool
    iterations: int
    residual_m: float          # max |IK(pose) - L| at the end
    message: str


def forward_kinematics(platform: Platform, lengths_m: np.ndarray,
                       initial: Pose | None = None, tolerance_m: float = 1e-12,
                       max_iterations: int = 50) -> ForwardKinematicsResult:
    """Plate pose from six joint-to-joint distances (Levenberg-Marquardt from a warm start).

    Args:
        lengths_m: L1..L6 (joint-to-joint, not extensions; add platform.leg_offsets_m to those).
        initial: warm start; the home pose when omitted.
    Returns:
        A result whose ``converged`` says whether the residual fell below tolerance_m.
    """
    target = np.asarray(lengths_m, dtype=float).reshape(6)
    if not np.all(np.isfinite(target)) or np.any(target <= 0):
        return ForwardKinematicsResult(None, False, 0, float('inf'),
                                       f'leg lengths must be finite and > 0, got {target}')
    pose = initial or platform.home_pose
    damping = 1e-6
    residual = inverse_kinematics(platform, pose).lengths_m[0] - target
    for it in range(1, max_iterations + 1):
        j = leg_jacobian(platform, pose)
        step = np.linalg.solve(j.T @ j + damping * np.eye(6), -j.T @ residual)
        trial = Pose.from_matrix(rotation_vector_to_matrix(step[3:]) @ pose.rotation,
                                 pose.position + step[:3])
        trial_res = inverse_kinematics(platform, trial).lengths_m[0] - target
        if np.linalg.norm(trial_res) < np.linalg.norm(residual):
            pose, residual, damping = trial, trial_res, max(damping / 10, 1e-12)
        else:
            damping *= 10
        if np.max(np.abs(residual)) < tolerance_m:
            return ForwardKinematicsResult(pose, True, it, float(np.max(np.abs(residual))),
                                           'converged')
        if damping > 1e6:
            break
    res = float(np.max(np.abs(residual)))
    return ForwardKinematicsResult(None, False, it, res,
                                   f'no convergence after {it} iterations (residual {res:.3g} m):'
                                   ' the lengths may not be an assembly of this platform')
