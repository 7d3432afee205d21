"""The paper method's calibration (section 2.3.1): a sweep of known heights and X/Y moves, and
the fit of each camera's "0" point, px/mm gain and sqrt(area) per height, into the
:class:`~stewart_vision.estimation.paper.PaperCalibration` the estimator reads.

:func:`calibrate_paper_method` drives a measurement function through the sweep (at each
height the home XY plus four X/Y moves, no rotation); the axes come from the home-height
moves. It works with the simulator (:func:`simulation_measure_fn`: render and detect), with
exact projections (:func:`synthetic_measure_fn`, the "sim-free" mode;
:func:`nominal_paper_calibration`) and on a real platform from recorded measurements at known
poses (:func:`calibrate_paper_from_records`, behind ``tools/calibrate_paper.py``).
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np

from stewart_vision.camera.model import CameraModel
from stewart_vision.estimation.paper import PaperCalibration
from stewart_vision.estimation.types import measurement_from_detection, synthetic_measurements
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose

MeasureFn = Callable[[Pose], dict]


# --- calibration sweep ---------------------------------------------------------------------------
HOME_ORIENTATION_TOLERANCE_RAD = 1e-4


def default_sweep_heights(platform: Platform, levels: int = 21) -> np.ndarray:
    """Plate height changes covering the markers' height range over the envelope, reachable."""
    env = platform.envelope
    radius = np.max(np.linalg.norm(platform.upper_joints_plate[:, :2], axis=1))
    reach = env.translation_m + radius * np.sin(env.rotation_rad) * 1.5
    heights = np.linspace(-reach, reach, levels)
    heights = np.union1d(heights, [0.0])
    ok = []
    for h in heights:
        pose = Pose(platform.home_pose.position + [0.0, 0.0, h], platform.home_pose.quaternion)
        if inverse_kinematics(platform, pose).reachable[0]:
            ok.append(h)
    return np.array(ok)


def sweep_poses(platform: Platform, heights_m: Iterable[float] | None = None,
                xy_step_m: float | None = None) -> list[Pose]:
    """The sweep: at each height the home XY and +-X, +-Y moves of xy_step_m, no rotation."""
    heights = default_sweep_heights(platform) if heights_m is None else np.asarray(heights_m)
    step = platform.envelope.translation_m / 2 if xy_step_m is None else float(xy_step_m)
    home = platform.home_pose
    out = []
    for h in heights:
        for dx, dy in ((0, 0), (step, 0), (-step, 0), (0, step), (0, -step)):
            out.append(Pose(home.position + [dx, dy, h], home.quaternion))
    return out


def calibrate_paper_method(platform: Platform, measure_fn: MeasureFn,
                           heights_m: Iterable[float] | None = None,
                           xy_step_m: float | None = None) -> PaperCalibration:
    """Drive ``measure_fn(pose) -> {camera: MarkerMeasurement}`` through the sweep and fit."""
    records = [(pose, measure_fn(pose)) for pose in sweep_poses(platform, heights_m, xy_step_m)]
    return calibrate_paper_from_records(platform, records)


def calibrate_paper_from_records(platform: Platform,
                                 records: Iterable[tuple[Pose, dict]]) -> PaperCalibration:
    """Fit a calibration from measurements at known poses (a real platform's recorded sweep).

    Every pose must have the home orientation. Poses are grouped by height (to 1e-6 m); at each
    height the centroids are fitted as ``c = zero + gain * U * dxy_mm`` (U orthonormal, from the
    home height's moves); a height with a single record (no X/Y moves) gets
    ``gain = gain_home * l / l_home`` (a pinhole's px/mm and sqrt(area) both scale with
    1/distance). The home height needs at least three non-collinear XY positions.
    """
    names = platform.cameras.names
    home = platform.home_pose
    groups: dict[float, list] = {}
    for pose, meas in records:
        # A real sweep's poses come from FK of commanded lengths: allow 1e-4 rad (0.006 deg).
        if pose.distance_to(home)[1] > HOME_ORIENTATION_TOLERANCE_RAD:
            raise ValueError('paper calibration records must have the home orientation '
                             f'(within {HOME_ORIENTATION_TOLERANCE_RAD:g} rad)')
        dz = float(pose.position[2] - home.position[2])
        key = next((k for k in groups if abs(k - dz) < 1e-6), dz)
        groups.setdefault(key, []).append((pose, meas))
    heights = np.array(sorted(groups))
    if not np.any(np.abs(heights) < 1e-6):
        raise ValueError('the calibration sweep must include the home height')
    k = len(heights)
    zero = np.zeros((3, k, 2))
    gain = np.full((3, k), np.nan)
    sqrt_area = np.zeros((3, k))
    axes = np.zeros((3, 2, 2))
    home_k = int(np.argmin(np.abs(heights)))
    fits = {}
    for i, name in enumerate(names):
        for j, h in enumerate(heights):
            dxy, cs, ls = [], [], []
            for pose, meas in groups[h]:
                m = meas.get(name)
                if m is None or m.centroid is None or not np.isfinite(m.area) or m.area <= 0:
                    raise ValueError(f'calibration: camera {name} saw no marker at pose '
                                     f'{np.round(pose.position, 4).tolist()}')
                dxy.append((pose.position[:2] - home.position[:2]) * 1e3)
                cs.append(np.asarray(m.centroid, float))
                ls.append(np.sqrt(m.area))
            dxy, cs, ls = np.array(dxy), np.array(cs), np.array(ls)
            at_home_xy = np.all(np.abs(dxy) < 1e-6, axis=1)
            design = np.hstack([np.ones((len(dxy), 1)), dxy])
            if len(dxy) >= 3 and np.linalg.matrix_rank(design) == 3:
                sol, *_ = np.linalg.lstsq(design, cs, rcond=None)
                fits[i, j] = (sol[1:].T, dxy, cs)       # M: px per mm, c = c0 + M dxy
                zero[i, j] = sol[0]
            elif np.any(at_home_xy):
                zero[i, j] = cs[at_home_xy].mean(axis=0)
            else:
                raise ValueError(f'calibration height {h:+.4f} m needs the home XY position '
                                 'or three non-collinear XY positions')
            sqrt_area[i, j] = ls[at_home_xy].mean() if np.any(at_home_xy) else ls.mean()
        if (i, home_k) not in fits:
            raise ValueError('the home height needs X/Y moves (three non-collinear positions) '
                             'to measure the px/mm gain and the image axes')
        m_home = fits[i, home_k][0]
        u, _, vt = np.linalg.svd(m_home)
        rot = u @ vt                                   # polar factor: px direction per base mm
        axes[i] = rot.T
        for j in range(k):
            if (i, j) in fits:
                _, dxy, cs = fits[i, j]
                pred = dxy @ rot.T
                gain[i, j] = np.sum((cs - zero[i, j]) * pred) / np.sum(pred * pred)
        for j in range(k):
            if not np.isfinite(gain[i, j]):
                gain[i, j] = gain[i, home_k] * sqrt_area[i, j] / sqrt_area[i, home_k]
    return PaperCalibration(names, heights, zero, gain, sqrt_area, axes)


def synthetic_measure_fn(platform: Platform, cameras: dict[str, CameraModel]) -> MeasureFn:
    """Measurements from exact projections of the true marker corners (no renderer)."""
    return lambda pose: synthetic_measurements(platform, cameras, pose)


def simulation_measure_fn(sim, detector_config=None, lens: dict | None = None) -> MeasureFn:
    """Drive a PlatformSimulation to the pose, render each camera and detect its marker."""
    from stewart_vision.detection.config import DetectorConfig
    from stewart_vision.detection.detector import detect_marker
    cfg = detector_config or DetectorConfig()

    def measure(pose: Pose) -> dict:
        sim.set_pose(pose)
        out = {}
        for name in sim.platform.cameras.names:
            camera_lens = (lens or {}).get(name)
            det = detect_marker(sim.render(name), cfg, lens=camera_lens)
            out[name] = measurement_from_detection(name, det, camera_lens)
        return out
    return measure


def nominal_paper_calibration(platform: Platform,
                              cameras: dict[str, CameraModel]) -> PaperCalibration:
    """The calibration of exact projections of the sweep through ``cameras`` (what the
    pose_estimator node uses without a paper_calibration_file)."""
    return calibrate_paper_method(platform, synthetic_measure_fn(platform, cameras))
