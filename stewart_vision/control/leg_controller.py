"""A leg-length controller closed through the vision feedback (no rclpy).

Command = IK(target) + integral correction, the correction integrating the error between the
target extensions and the extensions the cameras measured. The position actuators' own sag
(gravity against finite stiffness) is what the feedback removes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.ranges import check_ranges, ranged


@dataclass(frozen=True)
class LegControllerConfig:
    gain_per_s: float = ranged(
        2.0, ge=0.0, le=50.0, unit='1/s', doc='Integral gain of the vision correction',
        hint='the correction overshoots once gain_per_s times the feedback period reaches 2')
    max_correction_m: float = ranged(0.005, ge=0.0, unit='m',
                                     doc='Largest correction added to the IK command')

    def validate(self) -> None:
        """Raise ``ValueError`` (one line, what is allowed) for a field outside its range."""
        check_ranges(self)


class VisionLegController:
    def __init__(self, platform: Platform, target: Pose,
                 config: LegControllerConfig | None = None):
        config = config or LegControllerConfig()
        config.validate()
        ik = inverse_kinematics(platform, target)
        if not ik.reachable[0]:
            raise ValueError(f'target pose {target} is outside the legs\' stroke')
        self.platform = platform
        self.target_m = ik.extensions_m[0]
        self.gain = config.gain_per_s
        self.max_correction = config.max_correction_m
        self.correction_m = np.zeros(6)

    def update(self, measured_m: np.ndarray, dt_s: float) -> np.ndarray:
        """New six-leg command (m) from a measurement taken dt_s after the previous one."""
        measured = np.asarray(measured_m, dtype=float).reshape(6)
        if np.all(np.isfinite(measured)) and dt_s > 0:
            self.correction_m = np.clip(
                self.correction_m + self.gain * min(dt_s, 0.5) * (self.target_m - measured),
                -self.max_correction, self.max_correction)
        lo, hi = self.platform.stroke_m
        return np.clip(self.target_m + self.correction_m, lo, hi)

    def command(self) -> np.ndarray:
        lo, hi = self.platform.stroke_m
        return np.clip(self.target_m + self.correction_m, lo, hi)
