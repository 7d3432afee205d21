"""A MuJoCo simulation of the platform and offscreen renders of its three cameras.

Set ``MUJOCO_GL`` before importing this module (the default here is ``egl``): MuJoCo reads it
when it is first imported.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

os.environ.setdefault('MUJOCO_GL', 'egl')
import mujoco  # noqa: E402  (MUJOCO_GL must be set first)

from stewart_vision.camera.model import (  # noqa: E402
    CameraModel, intrinsics_from_fovy, optical_pose_from_mujoco)
from stewart_vision.geometry.kinematics import inverse_kinematics  # noqa: E402
from stewart_vision.sim.mjcf import build_mjcf, home_leg_directions, rotation_z_to  # noqa: E402
from stewart_vision.geometry.platform import LEG_NAMES, Platform  # noqa: E402
from stewart_vision.geometry.pose import Pose, matrix_to_quaternion  # noqa: E402


def _release_current_gl_context() -> None:
    """Unbind whatever EGL context this thread holds (the Renderer leaves its own bound)."""
    if os.environ.get('MUJOCO_GL') != 'egl':
        return
    from mujoco import egl
    from OpenGL import EGL
    if egl.EGL_DISPLAY is not None:
        EGL.eglMakeCurrent(egl.EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE,
                           EGL.EGL_NO_CONTEXT)


def new_offscreen_renderer(model, height: int, width: int):
    """A mujoco.Renderer that leaves no GL context bound to the creating thread."""
    renderer = mujoco.Renderer(model, height, width)
    _release_current_gl_context()
    return renderer


def close_offscreen_renderer(renderer) -> None:
    """Free a renderer (None is fine); a GL context still owned by a finished thread can no
    longer be freed from here, which is harmless at shutdown."""
    if renderer is None:
        return
    try:
        renderer.close()
    except Exception:  # noqa: BLE001 - GL context owned by another (finished) thread
        pass


def render_camera(renderer, data, camera) -> np.ndarray:
    """Render ``camera`` holding the renderer's GL context only meanwhile, so that another
    thread (a node's executor, or the one that closes the renderer) can use it next."""
    gl = getattr(renderer, '_gl_context', None)
    with gl.as_current() if hasattr(gl, 'as_current') else contextlib.nullcontext():
        renderer.update_scene(data, camera=camera)
        return renderer.render()


def average_blocks(img: np.ndarray, s: int) -> np.ndarray:
    """An image rendered ``s`` times larger, averaged over s x s blocks (the pixel-area
    integration of a real sensor); ``s == 1`` returns it as it is."""
    if s <= 1:
        return img
    h, w = img.shape[0] // s, img.shape[1] // s
    return np.rint(img.reshape(h, s, w, s, 3).mean(axis=(1, 3))).astype(np.uint8)


DEMO_FREQUENCIES_HZ = np.array([0.11, 0.13, 0.17, 0.07, 0.09, 0.05])


def demo_pose(platform: Platform, t: float, fraction: float = 0.8, speed: float = 1.0) -> Pose:
    """A smooth multi-axis trajectory inside ``fraction`` of the envelope (t in seconds);
    ``speed`` multiplies its frequencies (``DEMO_FREQUENCIES_HZ``, x, y, z, roll, pitch, yaw)."""
    tr, rot = platform.envelope.translation_m * fraction, platform.envelope.rotation_rad * fraction
    w = 2 * np.pi * DEMO_FREQUENCIES_HZ * speed
    phase = np.array([0.0, 1.1, 2.3, 0.7, 1.9, 2.9])
    s = np.sin(w * t + phase)
    home = platform.home_pose.position
    return Pose.from_rpy(home[0] + tr * s[0], home[1] + tr * s[1], home[2] + tr * s[2],
                         rot * s[3], rot * s[4], rot * s[5])


class PlatformSimulation:
    """Physics and rendering of one platform. Not thread-safe: use it from one thread."""

    def __init__(self, platform: Platform, width: int = 640, height: int = 480,
                 supersample: int = 1):
        if supersample < 1 or width <= 0 or height <= 0:
            raise ValueError('PlatformSimulation needs width, height > 0 and supersample >= 1')
        self.platform = platform
        self.width, self.height, self.supersample = int(width), int(height), int(supersample)
        self.mjcf = build_mjcf(platform, self.width, self.height, self.supersample)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        jid = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in LEG_NAMES]
        self._slide_qpos = np.array([self.model.jnt_qposadr[j] for j in jid])
        self._slide_dof = np.array([self.model.jnt_dofadr[j] for j in jid])
        self._ball_qpos = np.array([
            self.model.jnt_qposadr[mujoco.mj_name2id(
                self.model, mujoco.mjtObj.mjOBJ_JOINT, n + '_base')] for n in LEG_NAMES])
        plate_joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, 'plate')
        self._plate_qpos = self.model.jnt_qposadr[plate_joint]
        self._plate_dof = self.model.jnt_dofadr[plate_joint]
        self._plate_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, 'plate')
        self._home_rotations = np.array([rotation_z_to(u) for u in home_leg_directions(platform)])
        self._camera_ids = {
            n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, n)
            for n in platform.cameras.names}
        self._renderer = None
        self.set_pose(platform.home_pose)

    # --- state --------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def set_pose(self, pose: Pose) -> None:
        """Place the platform kinematically at a plate pose (legs assembled by IK), at rest.

        Raises ValueError when a leg would leave its stroke.
        """
        ik = inverse_kinematics(self.platform, pose)
        if not ik.reachable[0]:
            raise ValueError(f'pose {pose} puts legs outside their stroke: {ik.extensions_m[0]}')
        qpos = self.data.qpos
        qpos[self._plate_qpos:self._plate_qpos + 3] = pose.position
        x, y, z, w = pose.quaternion
        qpos[self._plate_qpos + 3:self._plate_qpos + 7] = [w, x, y, z]
        upper = pose.transform(self.platform.upper_joints_per_leg)
        for i in range(6):
            u = upper[i] - self.platform.lower_joints_base[i]
            local = self._home_rotations[i].T @ (u / np.linalg.norm(u))
            qx, qy, qz, qw = matrix_to_quaternion(rotation_z_to(local))
            qpos[self._ball_qpos[i]:self._ball_qpos[i] + 4] = [qw, qx, qy, qz]
        qpos[self._slide_qpos] = ik.extensions_m[0]
        self.data.qvel[:] = 0
        self.data.ctrl[:] = ik.extensions_m[0]
        mujoco.mj_forward(self.model, self.data)

    def set_leg_targets(self, extensions_m: np.ndarray) -> bool:
        """Command the six position actuators (extensions in m); False if any was clipped."""
        target = np.asarray(extensions_m, dtype=float).reshape(6)
        lo, hi = self.platform.stroke_m
        clipped = np.clip(target, lo, hi)
        self.data.ctrl[:] = clipped
        return bool(np.all(clipped == target))

    def step(self, seconds: float) -> None:
        """Advance the physics by ``seconds`` (rounded to whole time steps)."""
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        mujoco.mj_step(self.model, self.data, nstep=n)
        # mj_step leaves body and camera poses at the state before its last integration:
        # bring them up to date so renders and ground truth show the same instant.
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def plate_pose(self) -> Pose:
        """Ground-truth pose of the plate in the base frame, from the same state (qpos) as
        leg_extensions (data.xpos lags qpos by one step after mj_step)."""
        q = self.data.qpos[self._plate_qpos:self._plate_qpos + 7]
        return Pose(q[:3].copy(), [q[4], q[5], q[6], q[3]])

    def leg_extensions(self) -> np.ndarray:
        """Ground-truth extensions Lb_i: the physical positions of the six slides (m)."""
        return self.data.qpos[self._slide_qpos].copy()

    def leg_velocities(self) -> np.ndarray:
        return self.data.qvel[self._slide_dof].copy()

    def plate_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth plate velocity in base_link axes: (linear m/s of the plate origin,
        angular rad/s). MuJoCo's free joint holds the angular velocity in the plate's axes."""
        v = self.data.qvel[self._plate_dof:self._plate_dof + 6]
        return v[:3].copy(), self.plate_pose().rotation @ v[3:6]

    # --- cameras ------------------------------------------------------------------------------
    def camera_model(self, name: str) -> CameraModel:
        """Exact intrinsics and base-frame pose of a MuJoCo camera (for camera_info)."""
        cid = self._camera_id(name)
        k = intrinsics_from_fovy(self.width, self.height, np.radians(self.model.cam_fovy[cid]))
        pose = optical_pose_from_mujoco(self.data.cam_xpos[cid], self.data.cam_xmat[cid])
        return CameraModel(name, self.width, self.height, k, None, pose)

    def cameras(self) -> dict[str, CameraModel]:
        return {n: self.camera_model(n) for n in self.platform.cameras.names}

    def _camera_id(self, name: str) -> int:
        if name not in self._camera_ids:
            raise ValueError(f'unknown camera {name!r}; the model has {list(self._camera_ids)}')
        return self._camera_ids[name]

    def render(self, name: str) -> np.ndarray:
        """RGB uint8 image (height, width, 3) of a camera; with supersample s, rendered s times
        larger and averaged over s x s blocks (the pixel-area integration of a real sensor)."""
        cid = self._camera_id(name)
        if self._renderer is None:
            self._renderer = new_offscreen_renderer(self.model, self.height * self.supersample,
                                                    self.width * self.supersample)
        return average_blocks(render_camera(self._renderer, self.data, cid), self.supersample)

    def close(self) -> None:
        renderer, self._renderer = self._renderer, None
        close_offscreen_renderer(renderer)

    def __enter__(self) -> 'PlatformSimulation':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
