"""The simulated camera behind the camera node's ``mujoco`` backend: renders one camera of the
platform's MuJoCo scene at a given plate pose, through an ideal pinhole or a plumb_bob lens."""

from __future__ import annotations

import numpy as np

from stewart_vision.camera.sources import CameraSourceError
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.sim.lens import DistortingRenderer, simulation_lens
from stewart_vision.sim.simulation import PlatformSimulation


class MujocoSource:
    """Renders one camera of the simulated platform at a given plate pose."""

    def __init__(self, platform: Platform, name: str, width: int, height: int,
                 supersample: int = 1, distortion=None):
        if name not in platform.cameras.names:
            raise CameraSourceError(f'camera {name!r} is not in the platform description '
                                    f'(cameras.names = {list(platform.cameras.names)})')
        self.name = name
        self.sim = PlatformSimulation(platform, width, height, supersample)
        self.distortion = None if distortion is None or not np.any(distortion) else \
            np.asarray(distortion, dtype=float)
        self._lens_renderer = None
        if self.distortion is None:
            self.camera = self.sim.camera_model(name)
        else:
            self.camera = simulation_lens(self.sim, name, self.distortion)

    def render(self, pose: Pose) -> np.ndarray:
        self.sim.set_pose(pose)
        if self.distortion is None:
            return self.sim.render(self.name)
        if self._lens_renderer is None:     # created on the rendering thread (GL context)
            self._lens_renderer = DistortingRenderer(self.sim.model, self.sim.data, self.name,
                                                     self.camera)
        return self._lens_renderer.render()

    def close(self) -> None:
        if self._lens_renderer is not None:
            self._lens_renderer.close()
        self.sim.close()
