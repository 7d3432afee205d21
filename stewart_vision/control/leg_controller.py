"""A leg-length controller closed through the vision feedback (no rclpy).

Command = IK(target) + integral correction, the correction integrating the error between the
target extensions and the extensions the cameras measured. The position actuators' own sag
(gravity against finite stiffness) is what the feedback removes.
"""

from __future__ import annotations

import numpy as np

from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose


class VisionLegController:
    def __init__(self, platform: Platform, target: Pose, gain_per_s: float = 2.0,
                 max_correction_m: float = 0.005):
        ik = inverse_kinematics(platform, target)
        if not ik.reachable[0]:
            raise ValueError(f'target pose {target} is outside the legs\' stroke')
        if gain_per_s < 0 or max_correction_m < 0:
            raise ValueError('gain_per_s and max_correction_m must be >= 0')
        self.platform = platform
        self.target_m = ik.extensions_m[0]
        self.gain = gain_per_s
        self.max_correction = max_correction_m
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
