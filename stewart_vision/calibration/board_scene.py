"""A MuJoCo scene for rendering calibration boards through a platform camera's intrinsics.

The scene holds one camera at the world origin (MuJoCo convention: looking down its -z, +y up)
with the fovy and image size of the platform's cameras, and a chessboard on a mocap body that
:meth:`BoardScene.set_board_pose` places anywhere in front of it. Poses are given in the
camera's *optical* frame (x right, y down, z forward), as OpenCV's calibrateCamera reports them.

Board frame: origin at the first inner corner, x along the ``cols`` inner corners, y along the
``rows``, z into the board (away from the side that is printed), so that the object points
``ChessboardSpec.object_points()`` (z = 0) are the inner corners in OpenCV order. The squares
are black boxes whose top faces lie exactly in z = 0 on a white plate just behind them.

Set ``MUJOCO_GL`` (e.g. ``egl``) before importing this module.
"""

from __future__ import annotations

from dataclasses import dataclass
import os

import numpy as np

os.environ.setdefault('MUJOCO_GL', 'egl')
import mujoco  # noqa: E402  (MUJOCO_GL must be set first)

from stewart_vision.camera.model import (  # noqa: E402
    MUJOCO_TO_OPTICAL, CameraModel, intrinsics_from_fovy)
from stewart_vision.sim.mjcf import mjcf_vector  # noqa: E402
from stewart_vision.geometry.pose import (  # noqa: E402
    Pose, matrix_to_quaternion, rotation_vector_to_matrix)

# Black squares are boxes this thick (m) in front of the white plate: far thicker than the
# depth buffer's resolution at 1 m, far thinner than a pixel's footprint.
SQUARE_THICKNESS_M = 2e-5


@dataclass(frozen=True)
class ChessboardSpec:
    """A chessboard: ``cols`` x ``rows`` inner corners, squares ``square_m`` metres wide."""

    cols: int = 9
    rows: int = 6
    square_m: float = 0.025

    def __post_init__(self):
        if self.cols < 2 or self.rows < 2 or not self.square_m > 0:
            raise ValueError('a chessboard needs at least 2 x 2 inner corners and square_m > 0')

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows), as OpenCV's findChessboardCorners takes it."""
        return (self.cols, self.rows)

    def object_points(self) -> np.ndarray:
        """(cols * rows, 3) inner corners in the board frame (m), row by row, z = 0."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1) * self.square_m
        return pts.astype(np.float64)

    def outline(self, margin_squares: float = 1.0) -> np.ndarray:
        """(4, 3) corners of the board (with ``margin_squares`` of white beyond the squares)."""
        s = self.square_m
        lo, hi = -s * (1 + margin_squares), np.array([self.cols, self.rows]) * s + s * \
            margin_squares
        return np.array([[lo, lo, 0], [hi[0], lo, 0], [hi[0], hi[1], 0], [lo, hi[1], 0]])


def board_mjcf(board: ChessboardSpec, width: int, height: int, fovy_rad: float,
               offscreen_scale: int = 4) -> str:
    """MJCF text of the board scene (camera at the origin, board on a mocap body)."""
    s = board.square_m
    geoms = []
    # Squares (cols + 1) x (rows + 1); square (a, b) spans [(a - 1) s, a s] x [(b - 1) s, b s]
    # and is black where a + b is even (OpenCV needs the outer squares black at the corners).
    for b in range(board.rows + 1):
        for a in range(board.cols + 1):
            if (a + b) % 2:
                continue
            centre = [(a - 0.5) * s, (b - 0.5) * s, SQUARE_THICKNESS_M / 2]
            geoms.append(f'\n      <geom type="box" material="black" pos="{mjcf_vector(centre)}" '
                         f'size="{s / 2:.12g} {s / 2:.12g} {SQUARE_THICKNESS_M / 2:.12g}"/>')
    outline = board.outline(1.0)
    size = (outline[2, :2] - outline[0, :2]) / 2
    centre = (outline[2, :2] + outline[0, :2]) / 2
    # The white plate lies just behind the squares (board z points away from the camera).
    white_centre = [*centre, SQUARE_THICKNESS_M + 0.0025]
    white = (f'\n      <geom type="box" material="white" pos="{mjcf_vector(white_centre)}" '
             f'size="{mjcf_vector([*size, 0.0025])}"/>')
    fovy_deg = np.degrees(fovy_rad)
    return f'''<mujoco model="calibration_board">
  <compiler angle="radian"/>
  <visual>
    <global offwidth="{width * offscreen_scale}" offheight="{height * offscreen_scale}"/>
    <quality offsamples="8"/>
    <map znear="0.02" zfar="5"/>
    <headlight ambient="0.6 0.6 0.6" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
  </visual>
  <asset>
    <material name="black" rgba="0.04 0.04 0.04 1" specular="0" shininess="0" reflectance="0"/>
    <material name="white" rgba="0.95 0.95 0.95 1" specular="0" shininess="0" reflectance="0"/>
  </asset>
  <worldbody>
    <camera name="camera" pos="0 0 0" quat="1 0 0 0" fovy="{fovy_deg:.12g}"/>
    <body name="board" mocap="true" pos="0 0 -0.5">{white}{''.join(geoms)}
    </body>
  </worldbody>
</mujoco>
'''


class BoardScene:
    """Renders a chessboard seen by a camera with the platform cameras' intrinsics.

    The printed face (the squares, in the board's z = 0) faces the camera when the board
    frame's z points away from it (roughly along +z_optical).
    """

    def __init__(self, board: ChessboardSpec, width: int, height: int, fovy_rad: float):
        if width <= 0 or height <= 0 or not 0 < fovy_rad < np.pi:
            raise ValueError('BoardScene needs width, height > 0 and 0 < fovy_rad < pi')
        self.board = board
        self.width, self.height, self.fovy_rad = int(width), int(height), float(fovy_rad)
        self.model = mujoco.MjModel.from_xml_string(
            board_mjcf(board, self.width, self.height, self.fovy_rad))
        self.data = mujoco.MjData(self.model)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, 'camera')
        self._renderer = None
        mujoco.mj_forward(self.model, self.data)

    @staticmethod
    def for_platform(platform, board: ChessboardSpec, width: int = 640,
                     height: int = 480) -> 'BoardScene':
        """A scene whose camera has the platform cameras' fovy for this image size."""
        from stewart_vision.camera.rig import camera_fovy
        return BoardScene(board, width, height, camera_fovy(platform, width, height))

    def camera_model(self) -> CameraModel:
        """Exact pinhole intrinsics of the scene's camera (pose: identity, the optical frame)."""
        return CameraModel('board_camera', self.width, self.height,
                           intrinsics_from_fovy(self.width, self.height, self.fovy_rad), None,
                           Pose([0.0, 0.0, 0.0]))

    def set_board_pose(self, t_optical_board: Pose) -> None:
        """Place the board: t_optical_board maps board-frame points into the optical frame."""
        # World frame = MuJoCo camera frame; optical = world @ MUJOCO_TO_OPTICAL.
        rotation = MUJOCO_TO_OPTICAL @ t_optical_board.rotation
        position = MUJOCO_TO_OPTICAL @ t_optical_board.position
        x, y, z, w = matrix_to_quaternion(rotation)
        self.data.mocap_pos[0] = position
        self.data.mocap_quat[0] = [w, x, y, z]
        mujoco.mj_forward(self.model, self.data)

    def board_corners_px(self, t_optical_board: Pose) -> np.ndarray:
        """(N, 2) exact pixel positions of the inner corners for a board pose."""
        return self.camera_model().project_optical(
            t_optical_board.transform(self.board.object_points()))

    def render(self) -> np.ndarray:
        """RGB uint8 image (height, width, 3)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera_id)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> 'BoardScene':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def sample_board_poses(board: ChessboardSpec, camera: CameraModel, n: int,
                       rng: np.random.Generator, distance_m: tuple[float, float] = (0.3, 0.55),
                       max_tilt_rad: float = 0.7, margin_px: float = 10.0) -> list[Pose]:
    """n board poses T_optical_board that keep the whole board (with its white margin) in view.

    Board centres are spread over the image (so that the corners cover it), tilted up to
    max_tilt_rad about a random in-plane axis and turned up to 30 degrees in plane.
    """
    outline = board.outline(0.5)
    centre = np.array([board.cols - 1, board.rows - 1, 0.0]) * board.square_m / 2
    kinv = np.linalg.inv(camera.k)
    poses = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        z = rng.uniform(*distance_m)
        u = rng.uniform(0.15, 0.85) * camera.width
        v = rng.uniform(0.15, 0.85) * camera.height
        ray = kinv @ np.array([u, v, 1.0])
        target = ray / ray[2] * z
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt = rng.uniform(0.15, 1.0) * max_tilt_rad
        axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
        spin = rng.uniform(-0.5, 0.5)
        rotation = rotation_vector_to_matrix(axis * tilt) @ \
            rotation_vector_to_matrix([0.0, 0.0, spin])
        pose = Pose.from_matrix(rotation, target - rotation @ centre)
        corners = pose.transform(outline)
        if np.any(corners[:, 2] < 0.05):
            continue
        px = camera.project_optical(corners)
        if (np.all(px >= margin_px) and np.all(px[:, 0] <= camera.width - 1 - margin_px)
                and np.all(px[:, 1] <= camera.height - 1 - margin_px)):
            poses.append(pose)
    if len(poses) < n:
        raise ValueError(f'could only place {len(poses)} of {n} boards in view: use a smaller '
                         'board or larger distances')
    return poses
