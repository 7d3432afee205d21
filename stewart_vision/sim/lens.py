"""Rendering through a plumb_bob lens: MuJoCo renders ideal pinhole images only.

A :class:`DistortingRenderer` makes a MuJoCo camera (a PlatformSimulation camera or the
calibration board scene's) look as if it had a real lens with camera matrix K and plumb_bob
coefficients d (:class:`~stewart_vision.camera.model.CameraModel`):

1. For every output (distorted) pixel, sampled ``oversample`` x ``oversample`` times, the
   undistorted normalised ray is found with the lens's own inverse (OpenCV's iterative
   undistortPoints, the math of ``CameraModel.undistort_pixels``), checked to round-trip.
2. The scene is rendered once as an ideal pinhole with a *larger* field of view and a higher
   resolution, chosen so that every such ray is inside the render (no black borders) and the
   render has ``oversample`` times the lens's focal length in pixels.
3. ``cv2.remap`` (bilinear) samples the render at those rays and the samples are averaged over
   each output pixel (pixel-area integration, as a real sensor does).

So pixel (u, v) of the result sees what ``lens.project_optical`` maps to (u, v): the detector's
``lens`` argument and ``CameraModel.undistort_pixels`` undo it exactly (to the interpolation's
~0.05 px). Only the camera's fovy is changed while rendering, and restored afterwards.

Set ``MUJOCO_GL`` (e.g. ``egl``) before importing this module.
"""

from __future__ import annotations

from dataclasses import replace
import os

import numpy as np

os.environ.setdefault('MUJOCO_GL', 'egl')
import mujoco  # noqa: E402  (MUJOCO_GL must be set first)

from stewart_vision.camera.model import CameraModel  # noqa: E402
from stewart_vision.sim.simulation import (  # noqa: E402
    close_offscreen_renderer, new_offscreen_renderer, render_camera)

# A typical wide-angle webcam's barrel distortion (k1, k2, p1, p2, k3), for tests and demos.
WEBCAM_DISTORTION = np.array([-0.28, 0.09, 0.0, 0.0, 0.0])


def ideal_rays(lens: CameraModel, oversample: int = 1) -> np.ndarray:
    """(H * s, W * s, 2) undistorted normalised coordinates (x/z, y/z) of the sample points of
    every output pixel; the samples of pixel (u, v) sit at u + (i + 0.5) / s - 0.5."""
    s = int(oversample)
    offsets = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(lens.width)[:, None] + offsets[None, :]).ravel()
    v = (np.arange(lens.height)[:, None] + offsets[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    pixels = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
    if lens.has_distortion:
        xy = lens.undistort_normalized(pixels)
        # the iteration gives up silently where the model folds over: check the result.
        back = lens.distort_normalized(xy) @ lens.k[:2, :2].T + lens.k[:2, 2]
        worst = float(np.max(np.abs(back - pixels)))
        if worst > 0.01:
            raise ValueError(f'lens {lens.name}: distortion {lens.d} cannot be inverted over the '
                             f'whole image (error {worst:.3g} px); use smaller coefficients')
    else:
        kinv = np.linalg.inv(lens.k)
        xy = pixels @ kinv[:2, :2].T + kinv[:2, 2]
    return xy.reshape(lens.height * s, lens.width * s, 2)


class DistortingRenderer:
    """Renders one MuJoCo camera as seen through ``lens`` (see the module docstring).

    Args:
        model, data: the MuJoCo model and data (e.g. ``sim.model``, ``sim.data``).
        camera: the camera's name or id.
        lens: output size, K and plumb_bob d. Its pose is ignored.
        oversample: samples per output pixel along each axis (2 is plenty with MSAA).
    """

    def __init__(self, model, data, camera, lens: CameraModel, oversample: int = 2):
        if oversample < 1:
            raise ValueError('oversample must be >= 1')
        self.model, self.data, self.lens = model, data, lens
        self.oversample = int(oversample)
        if isinstance(camera, str):
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cid < 0:
                raise ValueError(f'unknown camera {camera!r}')
            camera = cid
        self.camera_id = int(camera)
        rays = ideal_rays(lens, self.oversample)
        f = self.oversample * max(lens.k[0, 0], lens.k[1, 1])
        half_w = int(np.ceil(f * np.max(np.abs(rays[..., 0])))) + 2
        half_h = int(np.ceil(f * np.max(np.abs(rays[..., 1])))) + 2
        self.render_width, self.render_height = 2 * half_w, 2 * half_h
        # MuJoCo's pinhole: f = (H/2) / tan(fovy/2), principal point at ((W-1)/2, (H-1)/2).
        self.render_fovy_deg = float(np.degrees(2 * np.arctan(half_h / f)))
        self.map_x = (f * rays[..., 0] + (self.render_width - 1) / 2).astype(np.float32)
        self.map_y = (f * rays[..., 1] + (self.render_height - 1) / 2).astype(np.float32)
        self._renderer = None

    def ideal_render(self) -> np.ndarray:
        """The wide, high-resolution pinhole render that the distorted image is sampled from."""
        vis = self.model.vis.global_
        if self._renderer is None:
            if vis.offwidth < self.render_width or vis.offheight < self.render_height:
                vis.offwidth = max(vis.offwidth, self.render_width)
                vis.offheight = max(vis.offheight, self.render_height)
            self._renderer = new_offscreen_renderer(self.model, self.render_height,
                                                    self.render_width)
        saved = float(self.model.cam_fovy[self.camera_id])
        try:
            self.model.cam_fovy[self.camera_id] = self.render_fovy_deg
            return render_camera(self._renderer, self.data, self.camera_id)
        finally:
            self.model.cam_fovy[self.camera_id] = saved

    def render(self) -> np.ndarray:
        """RGB uint8 image (lens.height, lens.width, 3) with the lens's distortion."""
        import cv2
        ideal = self.ideal_render()
        samples = cv2.remap(ideal, self.map_x, self.map_y, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        s = self.oversample
        if s == 1:
            return samples
        h, w = self.lens.height, self.lens.width
        out = samples.reshape(h, s, w, s, 3).mean(axis=(1, 3))
        return np.rint(out).astype(np.uint8)

    def close(self) -> None:
        renderer, self._renderer = self._renderer, None
        close_offscreen_renderer(renderer)


def simulation_lens(sim, name: str, d) -> CameraModel:
    """The simulated camera ``name``'s exact model (K, pose) with plumb_bob coefficients d."""
    return replace(sim.camera_model(name), d=np.asarray(d, dtype=float))


class DistortedSimulationCameras:
    """A PlatformSimulation's cameras rendered through plumb_bob lenses.

    ``render(name)`` replaces ``sim.render(name)``; ``cameras()`` returns the models the
    images follow (the simulation's exact K and pose, plus d), e.g. for the detector's ``lens``.

    Args:
        sim: a PlatformSimulation.
        distortion: one (5,) d for all cameras, or a dict of d by camera name.
    """

    def __init__(self, sim, distortion=WEBCAM_DISTORTION, oversample: int = 2):
        self.sim = sim
        names = sim.platform.cameras.names
        if isinstance(distortion, dict):
            self.distortion = {n: np.asarray(distortion[n], dtype=float) for n in names}
        else:
            self.distortion = {n: np.asarray(distortion, dtype=float) for n in names}
        self._renderers = {
            n: DistortingRenderer(sim.model, sim.data, n,
                                  simulation_lens(sim, n, self.distortion[n]), oversample)
            for n in names}

    def cameras(self) -> dict[str, CameraModel]:
        return {n: simulation_lens(self.sim, n, d) for n, d in self.distortion.items()}

    def render(self, name: str) -> np.ndarray:
        if name not in self._renderers:
            raise ValueError(f'unknown camera {name!r}; have {list(self._renderers)}')
        return self._renderers[name].render()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
