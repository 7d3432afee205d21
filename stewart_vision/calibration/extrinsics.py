"""Camera extrinsics (T_base_optical) from the platform's own markers at known plate poses.

Each camera sees its marker (camera i -> marker i: A, B, C). With the plate at a known pose
(from forward kinematics of known leg lengths, e.g. the home lengths, or lengths the leg
controller was driven to), the marker's four corners are known in the base frame
(``Platform.marker_corners_base``) and the camera pose follows from PnP.

Two pitfalls of a single square, and what is done about them:

* Correspondence and flip ambiguity. A plain square has no labelled corner: any of its 8
  symmetries (4 turns x mirror) fits equally well, and a planar PnP has two solutions (the
  "flip": the tilt mirrored about the line of sight), nearly equal for a square seen head-on.
  Candidates are made from every corner assignment with IPPE (both solutions), each refined
  over *all* observations with the assignment chosen per observation. Views at several plate
  poses (the plate moves and tilts) separate the candidates; when they cannot (e.g. home pose
  only), the candidate closest to a prior (the designed rig, ``camera_rig``) is taken and the
  result says it was ambiguous.
* Weak tilt conditioning. A 40 mm square seen head-on from 0.2 m fixes the camera's tilt only
  to ~0.1-0.3 degree per 0.05 px of corner noise, and the tilt trades against the lateral
  position (~0.2 m lever arm). Several plate poses spread the known points over a 3-D volume
  (tens of mm across, in depth too), which conditions it; ``std_position_m`` and
  ``std_rotation_rad`` (from the Gauss-Newton covariance) say whether enough poses were used.
  A chessboard laid on the plate at a known placement (``board_observation``) adds many points
  per view.

Units: metres, radians, pixels (raw, distorted image). Frames: base (REP 103, z up), plate,
camera optical (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools

import cv2
import numpy as np
from scipy.optimize import least_squares

from stewart_vision.calibration import CalibrationError
from stewart_vision.camera.model import CameraModel
from stewart_vision.geometry.kinematics import forward_kinematics
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.polygon import SQUARE_CORNER_ORDERINGS
from stewart_vision.geometry.pose import Pose, matrix_to_rotation_vector, rotation_vector_to_matrix

# The 8 ways of assigning 4 detected corners to a square's 4 known corners.
SQUARE_PERMUTATIONS = tuple(tuple(row) for row in SQUARE_CORNER_ORDERINGS.tolist())


@dataclass
class Observation:
    """Known 3-D points (base frame, m) and their measured pixels (raw image) in one view.

    ``permutations``: the orderings of image_points that may correspond to object_points
    (a plain square: all 8 symmetries; a chessboard: as found or reversed).
    """

    name: str
    object_points_base: np.ndarray        # (N, 3) m
    image_points: np.ndarray              # (N, 2) px
    permutations: tuple = ((0, 1, 2, 3),)
    facing_base: np.ndarray | None = None  # (3,) the side the points are seen from (normal)

    def ordered(self, perm_index: int) -> np.ndarray:
        return self.image_points[list(self.permutations[perm_index])]


def marker_observation(platform: Platform, camera_index: int, plate_pose: Pose,
                       corners_px: np.ndarray, name: str = '') -> Observation:
    """The marker of camera ``camera_index`` (0: A, 1: B, 2: C) at a plate pose."""
    corners = np.asarray(corners_px, dtype=float).reshape(4, 2)
    return Observation(name, platform.marker_corners_base(plate_pose)[camera_index], corners,
                       SQUARE_PERMUTATIONS, plate_pose.rotation[:, 2])


def board_observation(plate_pose: Pose, t_plate_board: Pose, board_points: np.ndarray,
                      corners_px: np.ndarray, name: str = '') -> Observation:
    """A chessboard lying on the plate: its inner corners (board frame, e.g.
    ``ChessboardSpec.object_points()``) placed by ``t_plate_board`` (board to plate frame)."""
    pts = plate_pose.compose(t_plate_board).transform(board_points)
    n = len(pts)
    # The board frame's z points into the board: it is seen from its -z side.
    return Observation(name, pts, np.asarray(corners_px, dtype=float).reshape(n, 2),
                       (tuple(range(n)), tuple(range(n - 1, -1, -1))),
                       -(plate_pose.rotation @ t_plate_board.rotation)[:, 2])


def plate_poses_from_extensions(platform: Platform, extensions_m) -> list[Pose]:
    """Plate poses from leg extensions Lb (N, 6) m by forward kinematics; raises
    CalibrationError for lengths that are not an assembly of the platform."""
    poses = []
    for i, ext in enumerate(np.atleast_2d(np.asarray(extensions_m, dtype=float))):
        if ext.shape != (6,):
            raise CalibrationError(f'pose {i}: need six leg extensions, got {ext.size}')
        fk = forward_kinematics(platform, ext + platform.leg_offsets_m)
        if not fk.converged:
            raise CalibrationError(f'pose {i}: leg extensions {ext.tolist()} m: {fk.message}')
        poses.append(fk.pose)
    return poses


def home_extensions(platform: Platform) -> np.ndarray:
    """Leg extensions (6,) m of the home pose."""
    from stewart_vision.geometry.kinematics import inverse_kinematics
    return inverse_kinematics(platform, platform.home_pose).extensions_m[0]


@dataclass
class ExtrinsicsResult:
    """One camera's pose and how well the observations fit it."""

    name: str
    pose: Pose                                   # T_base_optical
    rms_px: float
    max_px: float
    per_observation_rms_px: dict[str, float]
    std_position_m: np.ndarray                   # (3,) 1-sigma of the camera centre, base axes
    std_rotation_rad: np.ndarray                 # (3,) 1-sigma of the rotation, base axes
    ambiguous: bool = False                      # several poses fit; the prior chose
    alternatives: list[tuple[float, float]] = field(default_factory=list)  # (rms px, deg)

    def summary(self) -> str:
        x, y, z = self.pose.position
        rpy = np.degrees(self.pose.rpy())
        s = (f'{self.name}: position {x:+.5f} {y:+.5f} {z:+.5f} m, rpy {rpy[0]:+.3f} '
             f'{rpy[1]:+.3f} {rpy[2]:+.3f} deg; residual RMS {self.rms_px:.3f} px, max '
             f'{self.max_px:.3f} px over {len(self.per_observation_rms_px)} views; 1-sigma '
             f'{1e3 * np.max(self.std_position_m):.2f} mm, '
             f'{np.degrees(np.max(self.std_rotation_rad)):.3f} deg')
        if self.ambiguous:
            s += ('\n  AMBIGUOUS: other poses fit as well; the one nearest the designed rig was '
                  'taken. Add views at other plate poses (tilted, moved).')
        return s


def _from_params(p: np.ndarray) -> Pose:
    return Pose.from_matrix(rotation_vector_to_matrix(p[:3]), p[3:])


def _project(camera: CameraModel, p: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixels of base-frame points for camera parameters p = [rvec, t] of T_optical_base,
    through the camera's one projection (CameraModel.project_optical)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return camera.project_optical(points @ rotation_vector_to_matrix(p[:3]).T + p[3:])


def _best_permutations(camera, p, observations) -> tuple[list[int], float]:
    """Per observation the corner assignment that fits parameters p best; total squared px."""
    perms, total = [], 0.0
    for obs in observations:
        proj = _project(camera, p, obs.object_points_base)
        errs = [float(np.sum((proj - obs.ordered(i)) ** 2)) for i in range(len(obs.permutations))]
        i = int(np.argmin(errs))
        perms.append(i)
        total += errs[i]
    return perms, total


def _refine(camera, p0, observations, rounds: int = 3):
    p = p0.copy()
    perms = None
    for _ in range(rounds):
        new_perms, _ = _best_permutations(camera, p, observations)
        if new_perms == perms:
            break
        perms = new_perms
        obj = np.concatenate([o.object_points_base for o in observations])
        img = np.concatenate([o.ordered(i) for o, i in zip(observations, perms)])

        def residual(q):
            return (_project(camera, q, obj) - img).ravel()

        sol = least_squares(residual, p, method='lm', x_scale='jac', xtol=1e-14, ftol=1e-14)
        p = sol.x
    return p, perms


def _candidates(camera: CameraModel, observations: list[Observation], max_seed_views: int = 3):
    """Initial T_cam_base parameter vectors from IPPE on a few views, every assignment."""
    seeds = []
    for obs in observations[:max_seed_views]:
        ideal = camera.undistort_pixels(obs.image_points)
        for i in range(len(obs.permutations)):
            img = ideal[list(obs.permutations[i])]
            try:
                n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
                    obs.object_points_base.reshape(-1, 1, 3), img.reshape(-1, 1, 2), camera.k,
                    None, flags=cv2.SOLVEPNP_IPPE)
            except cv2.error:
                continue
            for r, t in zip(rvecs[:n], tvecs[:n]):
                seeds.append(np.concatenate([np.ravel(r), np.ravel(t)]))
    return seeds


def _sees_front(t_cam_base: Pose, observations: list[Observation]) -> bool:
    """True when every point is in front of the camera and every surface faces it."""
    centre = t_cam_base.inverse().position
    for obs in observations:
        if np.any(t_cam_base.transform(obs.object_points_base)[:, 2] <= 0):
            return False
        if obs.facing_base is not None and \
                (centre - obs.object_points_base.mean(axis=0)) @ obs.facing_base <= 0:
            return False
    return True


def _covariance_std(camera, p, observations, perms) -> tuple[np.ndarray, np.ndarray, float]:
    """1-sigma of the camera centre (m) and rotation (rad), base axes, from J^T J."""
    obj = np.concatenate([o.object_points_base for o in observations])
    img = np.concatenate([o.ordered(i) for o, i in zip(observations, perms)])

    def state(q):   # [camera centre in base, rotation vector of base_cam relative to p's]
        pose = _from_params(q).inverse()
        return np.concatenate([pose.position, matrix_to_rotation_vector(
            pose.rotation @ base_rot.T)])

    base_rot = _from_params(p).inverse().rotation
    eps = 1e-7
    r0 = (_project(camera, p, obj) - img).ravel()
    jac = np.empty((r0.size, 6))
    jstate = np.empty((6, 6))
    s0 = state(p)
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = eps
        jac[:, k] = ((_project(camera, p + dq, obj) - img).ravel() - r0) / eps
        jstate[:, k] = (state(p + dq) - s0) / eps
    dof = max(r0.size - 6, 1)
    sigma2 = max(float(r0 @ r0) / dof, (0.02) ** 2)   # floor: 0.02 px corner noise
    cov = jstate @ np.linalg.pinv(jac.T @ jac) @ jstate.T * sigma2
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    return std[:3], std[3:], float(np.sqrt(r0 @ r0 / max(len(obj), 1)))


def estimate_camera_pose(camera: CameraModel, observations: list[Observation],
                         prior: Pose | None = None, name: str | None = None) -> ExtrinsicsResult:
    """T_base_optical of one camera from known points (see the module docstring).

    Args:
        camera: intrinsics (K, d) of the camera; its pose is ignored.
        observations: at least one; more plate poses condition the result.
        prior: a rough T_base_optical (e.g. the designed rig's) to choose among poses that fit
            equally well; without it the best fit is taken.
    """
    name = name or camera.name
    observations = [o for o in observations if o is not None]
    if not observations:
        raise CalibrationError(f'{name}: no marker observations (was the marker found in any '
                               'image?)')
    seeds = _candidates(camera, observations)
    if not seeds:
        raise CalibrationError(f'{name}: PnP found no camera pose for the marker corners')
    # Rank the seeds over all views, refine the distinct good ones.
    scored = sorted(((_best_permutations(camera, s, observations)[1], k)
                     for k, s in enumerate(seeds)), key=lambda e: e[0])
    refined = []
    for _, k in scored[:16]:
        p, perms = _refine(camera, seeds[k], observations)
        _, cost = _best_permutations(camera, p, observations)
        if not _sees_front(_from_params(p), observations):
            continue
        pose = _from_params(p).inverse()
        if any(pose.distance_to(q)[0] < 1e-4 and pose.distance_to(q)[1] < 1e-3
               for _, _, q, _ in refined):
            continue
        refined.append((cost, p, pose, perms))
    if not refined:
        raise CalibrationError(f'{name}: no camera pose puts the marker in front of the camera')
    n_points = sum(len(o.object_points_base) for o in observations)
    refined.sort(key=lambda e: e[0])
    best_cost = refined[0][0]
    # Statistically indistinguishable fits: within 0.05 px^2 per point of the best, or 50 %.
    close = [e for e in refined if e[0] <= max(1.5 * best_cost, best_cost + 0.05 * n_points)]
    ambiguous = False
    chosen = close[0]
    if len(close) > 1:
        distinct = [e for e in close if e[2].distance_to(chosen[2])[1] > np.radians(2.0)]
        if distinct:
            ambiguous = True
            if prior is not None:
                chosen = min(close, key=lambda e: e[2].distance_to(prior)[1])
    cost, p, pose, perms = chosen
    std_pos, std_rot, rms = _covariance_std(camera, p, observations, perms)
    per_obs = {}
    worst = 0.0
    for obs, i in zip(observations, perms):
        err = np.linalg.norm(_project(camera, p, obs.object_points_base) - obs.ordered(i), axis=1)
        per_obs[obs.name] = float(np.sqrt(np.mean(err ** 2)))
        worst = max(worst, float(err.max()))
    alternatives = [(float(np.sqrt(e[0] / n_points)), float(np.degrees(
        e[2].distance_to(pose)[1]))) for e in refined if e is not chosen][:4]
    return ExtrinsicsResult(name, pose, rms, worst, per_obs, std_pos, std_rot, ambiguous,
                            alternatives)


# --- images to observations --------------------------------------------------------------------
def detect_marker_corners(image_rgb: np.ndarray, camera: CameraModel, config=None):
    """(4, 2) marker corners (raw px) in an RGB image, or None; uses marker_detection."""
    from stewart_vision.detection.config import DetectorConfig
    from stewart_vision.detection.detector import detect_marker
    det = detect_marker(image_rgb, config or DetectorConfig(),
                        lens=camera if camera.has_distortion else None)
    return np.asarray(det.corners, dtype=float) if det.found else None


def observations_from_images(platform: Platform, camera: CameraModel, camera_index: int,
                             frames, plate_poses: list[Pose], config=None
                             ) -> tuple[list[Observation], list[tuple[str, str]]]:
    """Marker observations from (name, RGB image) frames; frame i was taken at plate_poses[i]
    (a single pose applies to every frame). Returns (observations, skipped (name, reason))."""
    observations, skipped = [], []
    for i, (frame_name, image) in enumerate(frames):
        if len(plate_poses) == 1:
            pose = plate_poses[0]
        elif i < len(plate_poses):
            pose = plate_poses[i]
        else:
            raise CalibrationError(f'{camera.name}: more frames than plate poses '
                                   f'({len(plate_poses)}); give one leg-length entry per frame')
        corners = detect_marker_corners(image, camera, config)
        if corners is None:
            skipped.append((frame_name, 'marker not found'))
            continue
        observations.append(
            marker_observation(platform, camera_index, pose, corners, frame_name))
    return observations, skipped


def envelope_calibration_poses(platform: Platform, n: int, rng: np.random.Generator,
                               fraction: float = 0.9) -> list[Pose]:
    """Home plus n - 1 plate poses spread over the envelope (corners, then random) for a
    calibration run; the leg extensions to drive them to are ``inverse_kinematics``."""
    from stewart_vision.camera.rig import envelope_extremes
    from stewart_vision.geometry.kinematics import inverse_kinematics
    home = platform.home_pose
    extremes = envelope_extremes(platform)
    order = rng.permutation(len(extremes))
    poses = [home]
    for k in itertools.chain(order, itertools.repeat(None)):
        if len(poses) >= n:
            break
        if k is None:
            pose = platform.envelope.sample(rng, home, 1, fraction)[0]
        else:
            e = extremes[k]
            pose = Pose.from_matrix(
                rotation_vector_to_matrix(matrix_to_rotation_vector(e.rotation) * fraction),
                home.position + (e.position - home.position) * fraction)
        if inverse_kinematics(platform, pose).reachable[0]:
            poses.append(pose)
    return poses
