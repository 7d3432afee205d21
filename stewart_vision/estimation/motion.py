"""The plate's twist and the time-skew compensation of a frame set (no rclpy).

Each camera of a free-running rig saw the plate at its own stamp ``t_i``. The estimator
publishes the pose at the set's reference time ``t_ref`` (the newest stamp of the set) and
accounts for the motion between the stamps with a constant-velocity model:

* :class:`ConstantVelocityModel` fits a twist (linear velocity ``v`` in m/s and angular
  velocity ``w`` in rad/s, both in base_link axes) to the recent pose estimates: a least-squares
  line through their positions and through their rotation vectors relative to the newest one,
  over the last ``samples`` estimates not older than ``horizon_s``.
* :func:`skew_motion` turns a twist into the base-frame rigid motion ``D_i`` of the plate over
  ``dt = t_i - t_ref`` about the plate origin ``c``: ``x -> exp([w]x dt) (x - c) + c + v dt``,
  which is exactly the constant-twist motion of the plate (``R_i = exp([w]x dt) R``,
  ``p_i = p + v dt``).
* :class:`SkewCompensatedFusion` fits the pose at ``t_ref`` with camera ``i`` seeing the plate
  through ``D_i`` (:meth:`MultiviewEstimator.estimate`'s ``motions``), adds the result to the
  model and returns it with the twist at ``t_ref``. While no twist is known (the first two
  sets, after a gap longer than ``horizon_s`` or a reset), a skewed set is not the pose at any
  one time: it only seeds the model, with its fit without the residual limit (so a
  fast-moving plate is tracked too), and is returned as rejected, so never published.
  Estimators without ``motions`` (the paper method) fuse every set uncompensated.
"""

from __future__ import annotations

from collections import deque
import copy
import dataclasses
from dataclasses import dataclass
import inspect

import numpy as np

from stewart_vision.estimation.types import PoseEstimate, rejected
from stewart_vision.geometry.pose import (Pose, matrix_to_rotation_vector,
                                          rotation_vector_to_matrix)


@dataclass(frozen=True)
class Twist:
    """Plate velocity in base_link axes: linear (m/s) of the plate origin, angular (rad/s)."""

    linear: np.ndarray
    angular: np.ndarray


ZERO_TWIST = Twist(np.zeros(3), np.zeros(3))


class ConstantVelocityModel:
    """A twist fitted to the recent pose estimates (see the module doc)."""

    def __init__(self, samples: int = 5, horizon_s: float = 1.0):
        if samples < 2:
            raise ValueError('the constant-velocity model needs >= 2 samples')
        if not horizon_s > 0:
            raise ValueError('the velocity horizon must be > 0 s')
        self.horizon_ns = int(horizon_s * 1e9)
        self._history: deque = deque(maxlen=int(samples))

    def reset(self) -> None:
        self._history.clear()

    def add(self, stamp_ns: int, pose: Pose, seed: bool = False) -> None:
        """Add an estimate at ``stamp_ns``; ``seed``: an uncompensated fit of a skewed set (it
        lags its stamp), used only while fewer than two proper estimates are recent."""
        if self._history and stamp_ns <= self._history[-1][0]:
            self.reset()            # time went back: the history says nothing about now
        self._history.append((int(stamp_ns), pose, bool(seed)))

    def twist(self, at_ns: int) -> Twist | None:
        """The twist from the estimates within ``horizon_s`` before ``at_ns``; None with fewer
        than two. Seeds and proper estimates are never mixed (their lags differ)."""
        recent = [e for e in self._history if 0 <= at_ns - e[0] <= self.horizon_ns]
        firm = [(t, p) for t, p, seed in recent if not seed]
        seeds = [(t, p) for t, p, seed in recent if seed]
        recent = firm if len(firm) >= 2 else seeds
        if len(recent) < 2:
            return None
        t0, ref = recent[-1]
        dt = np.array([(t - t0) * 1e-9 for t, _ in recent])
        pos = np.array([p.position for _, p in recent])
        rot = np.array([matrix_to_rotation_vector(p.rotation @ ref.rotation.T)
                        for _, p in recent])
        a = np.stack([np.ones_like(dt), dt], axis=1)
        (_, v), (_, w) = (np.linalg.lstsq(a, y, rcond=None)[0] for y in (pos, rot))
        return Twist(v, w)


def skew_motion(twist: Twist, centre: np.ndarray, dt_s: float) -> Pose:
    """Base-frame rigid motion of the plate over ``dt_s`` at a constant ``twist``, about the
    plate origin ``centre`` (m, base_link): ``x -> R_d (x - c) + c + v dt``."""
    r = rotation_vector_to_matrix(np.asarray(twist.angular, dtype=float) * dt_s)
    c = np.asarray(centre, dtype=float)
    return Pose.from_matrix(r, c + np.asarray(twist.linear, dtype=float) * dt_s - r @ c)


def predict(pose: Pose, twist: Twist, dt_s: float) -> Pose:
    """``pose`` moved by ``twist`` over ``dt_s``."""
    return skew_motion(twist, pose.position, dt_s).compose(pose)


def skew_motions(stamps: dict, ref_ns: int, twist: Twist, centre) -> dict[str, Pose]:
    """``D_i`` of each camera: the motion from ``ref_ns`` to its stamp (ns)."""
    return {c: skew_motion(twist, centre, (t - ref_ns) * 1e-9) for c, t in stamps.items()}


class SkewCompensatedFusion:
    """Fuses frame sets at their reference time and keeps the plate's twist (module doc).

    Args:
        estimator: a pose estimator (``estimate(measurements[, motions])``).
        compensate: False fuses every set as if all cameras saw one instant (the baseline).
    """

    def __init__(self, estimator, compensate: bool = True, samples: int = 5,
                 horizon_s: float = 1.0):
        self.estimator = estimator
        self.compensate = bool(compensate)
        self.model = ConstantVelocityModel(samples, horizon_s)
        try:
            self._takes_motions = 'motions' in inspect.signature(estimator.estimate).parameters
        except (TypeError, ValueError):
            self._takes_motions = False
        self.last_pose: tuple[int, Pose] | None = None
        self.compensated = False

    def reset(self) -> None:
        self.model.reset()
        self.last_pose = None
        reset = getattr(self.estimator, 'reset', None)
        if reset is not None:
            reset()

    def _seed(self, measurements: dict, ref_ns: int) -> None:
        """Start the velocity model from a skewed set while no twist is known: its fit
        (without the residual limit, which a moving plate's skewed set can fail) seeds the
        model; it is never returned, so never published."""
        config = getattr(self.estimator, 'config', None)
        relaxed = self.estimator
        if config is not None and hasattr(config, 'max_rms_residual_px'):
            relaxed = copy.copy(self.estimator)
            relaxed.config = dataclasses.replace(config, max_rms_residual_px=float('inf'))
        seed = relaxed.estimate(measurements)
        if seed.valid:
            self.model.add(ref_ns, seed.pose, seed=True)
            self.last_pose = (ref_ns, seed.pose)

    def fuse(self, measurements: dict, stamps: dict, ref_ns: int,
             ) -> tuple[PoseEstimate, Twist | None]:
        """The pose at ``ref_ns`` (ns) from measurements taken at ``stamps[camera]``, and the
        twist at ``ref_ns`` (None while unknown: fewer than two recent estimates)."""
        motions = None
        self.compensated = False
        skewed = any(t != ref_ns for t in stamps.values())
        if self.compensate and skewed and self._takes_motions:
            twist = self.model.twist(ref_ns)
            if twist is None or self.last_pose is None:
                # The motion between the stamps is unknown: an uncompensated pose of a skewed
                # set is not the pose at any one time, so it only seeds the model.
                self._seed(measurements, ref_ns)
                return rejected('velocity unknown yet: skewed set used to start the '
                                'constant-velocity model'), None
            t_last, pose_last = self.last_pose
            centre = predict(pose_last, twist, (ref_ns - t_last) * 1e-9).position
            motions = skew_motions(stamps, ref_ns, twist, centre)
            self.compensated = True
        result = (self.estimator.estimate(measurements, motions=motions) if motions
                  else self.estimator.estimate(measurements))
        if not result.valid:
            return result, None
        self.model.add(ref_ns, result.pose)
        self.last_pose = (ref_ns, result.pose)
        return result, self.model.twist(ref_ns)
