"""The simulated camera behind the camera node's ``mujoco`` backend: renders one camera of the
platform's MuJoCo scene at a given plate pose, through an ideal pinhole or a plumb_bob lens.

Pinhole cameras of one process share one scene (:class:`SharedScene`: one MuJoCo model and
data per platform and image size), so the ``pipeline``'s three camera nodes build and pose one
model, not three, and a pose is set once for the cameras that render the same scene state;
each camera keeps its own renderer, so renders run in parallel.
"""

from __future__ import annotations

import contextlib
import os
import threading

import numpy as np

from stewart_vision.camera.model import CameraModel
from stewart_vision.camera.sources import CameraSourceError
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.sim.lens import DistortingRenderer, simulation_lens
from stewart_vision.sim.simulation import (PlatformSimulation, average_blocks,
                                           close_offscreen_renderer, new_offscreen_renderer)
from stewart_vision.sim.webcam import ENCODINGS, deliver

# STEWART_VISION_SHARED_SCENE=0: one model per camera, as before (for benchmarks).
SHARE_SCENES = os.environ.get('STEWART_VISION_SHARED_SCENE', '1') != '0'
_SCENES: dict = {}
_SCENES_LOCK = threading.Lock()


class SharedScene:
    """One PlatformSimulation used by several cameras. Posing the model and copying it into a
    camera's scene (mjv_updateScene) happen under the scene's lock; each camera has its own
    offscreen renderer (GL context), so the renders themselves run in parallel."""

    def __init__(self, key, platform: Platform, width: int, height: int, supersample: int):
        self.key = key
        self.sim = PlatformSimulation(platform, width, height, supersample)
        self.lock = threading.Lock()
        self.users = 0
        self._pose_key = None
        self._renderers: dict = {}
        self.renders = self.poses_set = 0

    def render(self, pose: Pose, name: str) -> np.ndarray:
        sim = self.sim
        cid = sim._camera_id(name)
        key = (*pose.position.tolist(), *pose.quaternion.tolist())
        with self.lock:
            if key != self._pose_key:
                self._pose_key = None
                sim.set_pose(pose)          # raises ValueError outside the stroke
                self._pose_key = key
                self.poses_set += 1
            renderer = self._renderers.get(name)
            if renderer is None:
                renderer = self._renderers[name] = new_offscreen_renderer(
                    sim.model, sim.height * sim.supersample, sim.width * sim.supersample)
            renderer.update_scene(sim.data, camera=cid)     # CPU only: no GL context
            self.renders += 1
        gl = getattr(renderer, '_gl_context', None)
        with gl.as_current() if hasattr(gl, 'as_current') else contextlib.nullcontext():
            img = renderer.render()
        return average_blocks(img, sim.supersample)

    def close(self) -> None:
        renderers, self._renderers = self._renderers, {}
        for r in renderers.values():
            close_offscreen_renderer(r)
        self.sim.close()


def shared_scene(platform: Platform, width: int, height: int, supersample: int) -> SharedScene:
    """The process's scene for this platform description and image size (created on first
    use; release it with :func:`release_scene`)."""
    key = (platform.source or id(platform), int(width), int(height), int(supersample))
    with _SCENES_LOCK:
        scene = _SCENES.get(key)
        if scene is None:
            scene = _SCENES[key] = SharedScene(key, platform, width, height, supersample)
        scene.users += 1
        return scene


def release_scene(scene: SharedScene) -> None:
    with _SCENES_LOCK:
        scene.users -= 1
        if scene.users > 0:
            return
        _SCENES.pop(scene.key, None)
    scene.close()


class MujocoSource:
    """Renders one camera of the simulated platform at a given plate pose, delivered in a
    webcam's colour format (``encoding``: :data:`~stewart_vision.sim.webcam.ENCODINGS`)."""

    def __init__(self, platform: Platform, name: str, width: int, height: int,
                 supersample: int = 1, distortion=None, share: bool | None = None,
                 encoding: str = 'rgb8', jpeg_quality: int = 80):
        if name not in platform.cameras.names:
            raise CameraSourceError(f'camera {name!r} is not in the platform description '
                                    f'(cameras.names = {list(platform.cameras.names)})')
        if encoding not in ENCODINGS:
            raise CameraSourceError(f'encoding {encoding!r} is not one of {list(ENCODINGS)}')
        if encoding == 'yuyv' and width % 2:
            raise CameraSourceError(f'encoding yuyv needs an even width (got {width})')
        if not 1 <= jpeg_quality <= 100:
            raise CameraSourceError(f'jpeg_quality must be in 1..100 (got {jpeg_quality})')
        self.name = name
        self.encoding, self.jpeg_quality = encoding, int(jpeg_quality)
        self.distortion = None if distortion is None or not np.any(distortion) else \
            np.asarray(distortion, dtype=float)
        share = SHARE_SCENES if share is None else share
        self.scene = None
        if share and self.distortion is None:
            self.scene = shared_scene(platform, width, height, supersample)
            self.sim = self.scene.sim
        else:
            self.sim = PlatformSimulation(platform, width, height, supersample)
        self._lens_renderer = None
        if self.distortion is None:
            self.camera = self.sim.camera_model(name)
        else:
            self.camera = simulation_lens(self.sim, name, self.distortion)

    def camera_info(self) -> CameraModel:
        """The simulated camera (its lens, its pose in the base frame)."""
        return self.camera

    def render(self, pose: Pose) -> np.ndarray:
        """The RGB uint8 image (H, W, 3) of the plate at ``pose``, as the webcam delivers it.
        (Not a :class:`~stewart_vision.camera.sources.Source`: what it shows is given, not
        read; the camera node's mujoco backend renders at the sim's trigger or ticks.)"""
        return deliver(self._render(pose), self.encoding, self.jpeg_quality)

    def render_rolling(self, poses, shutter) -> np.ndarray:
        """The image of a rolling shutter (:class:`~stewart_vision.sim.webcam.RollingShutter`)
        from the plate's poses at its ``offsets_s``, as the webcam delivers it."""
        return deliver(shutter.compose([self._render(p) for p in poses]), self.encoding,
                       self.jpeg_quality)

    def _render(self, pose: Pose) -> np.ndarray:
        if self.scene is not None:
            return self.scene.render(pose, self.name)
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
        if self.scene is not None:
            scene, self.scene = self.scene, None
            release_scene(scene)
        else:
            self.sim.close()
