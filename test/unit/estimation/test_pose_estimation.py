"""Multiview pose estimation against independent truth: projected corners of known poses."""

from dataclasses import replace

import numpy as np
import pytest

from stewart_vision.calibration.paper import nominal_paper_calibration
from stewart_vision.geometry.pose import Pose, matrix_to_rotation_vector
from stewart_vision.estimation.methods import METHODS, make_estimator
from stewart_vision.estimation.multiview import MultiviewEstimator
from stewart_vision.estimation.types import (MarkerMeasurement, PoseEstimate,
                                             measurement_from_corners, measurement_from_detection,
                                             synthetic_measurements)
from stewart_vision.geometry.polygon import polygon_area_centroid

DISTORTION = np.array([-0.25, 0.08, 0.001, -0.0015, 0.002])


@pytest.fixture(scope='module')
def distorted(cameras):
    return {n: replace(c, d=DISTORTION) for n, c in cameras.items()}


def pose_error(truth: Pose, est: Pose) -> np.ndarray:
    """[dx, dy, dz, rot_x, rot_y, rot_z] in the covariance's convention (base axes)."""
    return np.r_[est.position - truth.position,
                 matrix_to_rotation_vector(est.rotation @ truth.rotation.T)]


def test_pose_jacobian_matches_finite_differences(platform, distorted):
    est = MultiviewEstimator(platform, distorted)
    names = list(platform.cameras.names)
    pose = Pose.from_rpy(0.01, -0.02, 0.26, 0.1, -0.05, 0.1)
    _, jac = est._project(names, pose.rotation, pose.position)
    from stewart_vision.geometry.pose import rotation_vector_to_matrix
    e = 1e-7
    cols = []
    for k in range(6):
        d = np.zeros(6)
        d[k] = e
        plus = est._project(names, rotation_vector_to_matrix(d[3:]) @ pose.rotation,
                            pose.position + d[:3], jac=False)[0]
        minus = est._project(names, rotation_vector_to_matrix(-d[3:]) @ pose.rotation,
                             pose.position - d[:3], jac=False)[0]
        cols.append(((plus - minus) / (2 * e)).ravel())
    np.testing.assert_allclose(jac, np.array(cols).T, rtol=1e-5, atol=1e-2)


@pytest.mark.parametrize('distortion', [False, True])
def test_exact_corners_recover_pose(platform, cameras, distorted, distortion):
    cams = distorted if distortion else cameras
    est = MultiviewEstimator(platform, cams)
    rng = np.random.default_rng(1)
    for truth in platform.envelope.sample(rng, platform.home_pose, 40):
        result = est.estimate(synthetic_measurements(platform, cams, truth))
        assert result.valid, result.reason
        assert result.reason == ''
        t, r = truth.distance_to(result.pose)
        assert t < 1e-9 and r < 1e-9
        assert result.rms_residual_px < 1e-6
        assert result.covariance.shape == (6, 6)
        assert np.all(np.linalg.eigvalsh(result.covariance) > 0)


def test_distortion_is_modelled(platform, cameras, distorted):
    """Corners seen through a distorting lens, fitted with a pinhole model: clearly wrong."""
    truth = Pose.from_rpy(0.02, 0.01, 0.26, 0.05, 0.0, 0.0)
    meas = synthetic_measurements(platform, distorted, truth)
    good = MultiviewEstimator(platform, distorted).estimate(meas)
    bad = MultiviewEstimator(platform, cameras, max_rms_residual_px=1e9).estimate(meas)
    assert good.valid and truth.distance_to(good.pose)[0] < 1e-9
    assert bad.rms_residual_px > 100 * max(good.rms_residual_px, 1e-9) or \
        truth.distance_to(bad.pose)[0] > 1e-5


def test_noise_is_consistent_with_covariance(platform, cameras):
    sigma = 0.02
    est = MultiviewEstimator(platform, cameras, corner_noise_px=sigma)
    rng = np.random.default_rng(2)
    errors, nees = [], []
    for truth in platform.envelope.sample(rng, platform.home_pose, 300):
        result = est.estimate(synthetic_measurements(platform, cameras, truth, sigma, rng))
        assert result.valid, result.reason
        e = pose_error(truth, result.pose)
        errors.append(e / np.sqrt(np.diag(result.covariance)))
        nees.append(e @ np.linalg.solve(result.covariance, e))
    errors = np.array(errors)
    # sigma = max(corner_noise, measured) slightly inflates the covariance: NEES a bit under 6.
    assert 4.0 < np.mean(nees) < 7.0, np.mean(nees)
    per_axis = np.std(errors, axis=0)
    assert np.all((per_axis > 0.7) & (per_axis < 1.2)), per_axis
    assert np.all(np.abs(np.mean(errors, axis=0)) < 0.25)


def test_no_flip_at_home_from_tilted_starts(platform, cameras):
    rng = np.random.default_rng(3)
    est = MultiviewEstimator(platform, cameras)
    home = platform.home_pose
    starts = [Pose.from_rpy(0, 0, 0.25, 0.3, -0.3, 0.2), Pose.from_rpy(0, 0, 0.25, -0.3, 0.3, 0),
              Pose.from_rpy(0.02, -0.02, 0.22, 0.2, 0.2, -0.2), None]
    for start in starts:
        for _ in range(5):
            est.reset()
            est._last = start          # a deliberately wrong warm start (None: cold start)
            result = est.estimate(synthetic_measurements(platform, cameras, home, 0.05, rng))
            assert result.valid, result.reason
            t, r = home.distance_to(result.pose)
            # 0.05 px noise gives ~1e-5 m / 1e-4 rad; the mirror solution would be degrees off.
            assert t < 1e-4 and r < 1e-3, (start, t, r)
            e = pose_error(home, result.pose)
            assert e @ np.linalg.solve(result.covariance, e) < 40


def test_cold_start_everywhere_in_envelope(platform, cameras):
    rng = np.random.default_rng(4)
    est = MultiviewEstimator(platform, cameras)
    for truth in platform.envelope.sample(rng, platform.home_pose, 30):
        est.reset()
        result = est.estimate(synthetic_measurements(platform, cameras, truth, 0.02, rng))
        assert result.valid and truth.distance_to(result.pose)[0] < 1e-4


def test_corner_order_does_not_matter(platform, cameras):
    truth = Pose.from_rpy(-0.01, 0.02, 0.24, -0.1, 0.08, 0.12)
    meas = synthetic_measurements(platform, cameras, truth)
    est = MultiviewEstimator(platform, cameras)
    for shift, reverse in [(1, False), (2, True), (3, False), (0, True)]:
        est.reset()
        shuffled = {}
        for n, m in meas.items():
            c = np.roll(m.corners, shift, axis=0)
            shuffled[n] = MarkerMeasurement(n, c[::-1] if reverse else c, m.centroid, m.area)
        result = est.estimate(shuffled)
        assert result.valid and truth.distance_to(result.pose)[0] < 1e-9


def test_two_markers(platform, cameras):
    truth = Pose.from_rpy(0.01, 0.0, 0.255, 0.05, -0.03, 0.02)
    meas = dict(synthetic_measurements(platform, cameras, truth))
    meas['camera_c'] = MarkerMeasurement('camera_c', None, None, 0.0)
    r3 = MultiviewEstimator(platform, cameras).estimate(meas)
    assert not r3.valid and r3.pose is None and 'need 3' in r3.reason and 'camera_c' in r3.reason
    r2 = MultiviewEstimator(platform, cameras, min_markers=2).estimate(meas)
    assert r2.valid and truth.distance_to(r2.pose)[0] < 1e-9
    with pytest.raises(ValueError):
        MultiviewEstimator(platform, cameras, min_markers=1)


def test_rejections_never_raise(platform, cameras):
    est = MultiviewEstimator(platform, cameras)
    home = synthetic_measurements(platform, cameras, platform.home_pose)

    def with_corners(name, corners):
        m = dict(home)
        m[name] = MarkerMeasurement(name, corners, None, 0.0)
        return m

    nan = home['camera_a'].corners.copy()
    nan[2, 1] = np.nan
    r = est.estimate(with_corners('camera_a', nan))
    assert not r.valid and 'non-finite' in r.reason
    moved = home['camera_b'].corners.copy()
    moved[0] += [20.0, 0.0]
    r = est.estimate(with_corners('camera_b', moved))
    assert not r.valid and r.pose is None and 'rms residual' in r.reason
    assert r.rms_residual_px > 0.5
    # Out of the workspace (legs beyond their stroke) but well seen by the cameras.
    high = Pose.from_rpy(0, 0, platform.home_height_m + 0.09, 0, 0, 0)
    r = est.estimate(synthetic_measurements(platform, cameras, high))
    assert not r.valid and 'workspace' in r.reason
    for bad in ({}, None, {'camera_a': None}, with_corners('camera_a', np.zeros((3, 2))),
                with_corners('camera_a', np.zeros((4, 2))),
                with_corners('camera_a', np.full((4, 2), np.inf)),
                with_corners('camera_a', 'garbage'),
                {n: MarkerMeasurement(n, np.random.default_rng(0).uniform(0, 1e9, (4, 2)), None, 0)
                 for n in platform.cameras.names}):
        r = est.estimate(bad)
        assert isinstance(r, PoseEstimate) and not r.valid and r.pose is None and r.reason
    # The rejections left no state: a good set still works.
    assert est.estimate(home).valid


def test_warm_start_and_speed(platform, cameras):
    import time
    est = MultiviewEstimator(platform, cameras)
    rng = np.random.default_rng(5)
    sets = [synthetic_measurements(platform, cameras, p, 0.02, rng)
            for p in platform.envelope.sample(rng, platform.home_pose, 60, fraction=0.2)]
    est.estimate(sets[0])
    t0 = time.perf_counter()
    for m in sets:
        assert est.estimate(m).valid
    per = (time.perf_counter() - t0) / len(sets)
    assert per < 0.02, per      # ~1.5 ms on a desktop core; loose for loaded CI machines


def test_method_table(platform, cameras):
    assert set(METHODS) == {'multiview', 'paper'}
    truth = Pose.from_rpy(0.005, -0.004, 0.252, 0.02, 0.01, -0.03)
    meas = synthetic_measurements(platform, cameras, truth)
    options = {'multiview': {'min_markers': 3, 'max_rms_residual_px': 0.5,
                             'corner_noise_px': 0.03},
               'paper': {'calibration': nominal_paper_calibration(platform, cameras)}}
    for name in METHODS:
        est = make_estimator(name, platform, cameras, **options[name])
        r = est.estimate(meas)
        assert r.valid and truth.distance_to(r.pose)[0] < 1e-4, (name, r)
        est.reset()
    with pytest.raises(ValueError):
        make_estimator('nonsense', platform, cameras)
    with pytest.raises(ValueError):
        make_estimator('multiview', platform, cameras, no_such_parameter=1)
    with pytest.raises(ValueError):
        make_estimator('paper', platform, cameras, min_markers=3)


def test_measurement_helpers():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    area, centroid = polygon_area_centroid(sq)
    assert area == pytest.approx(4.0)
    np.testing.assert_allclose(centroid, [1, 1])
    m = measurement_from_corners('c', sq)
    assert m.found and m.area == pytest.approx(4.0)
    assert not measurement_from_corners('c', None).found

    class Det:
        found, corners, centroid, area = True, sq, np.array([1.0, 1.0]), 4.0
    assert measurement_from_detection('c', Det()).area == 4.0
    Det.found = False
    assert measurement_from_detection('c', Det()).corners is None


def test_rendered_images(platform):
    """A few poses rendered by MuJoCo and measured by the marker detector."""
    from stewart_vision.detection.config import DetectorConfig
    from stewart_vision.detection.detector import detect_marker
    from stewart_vision.sim.simulation import PlatformSimulation
    rng = np.random.default_rng(6)
    with PlatformSimulation(platform, 320, 240) as sim:
        cams = sim.cameras()
        est = MultiviewEstimator(platform, cams)
        for truth in [platform.home_pose] + platform.envelope.sample(rng, platform.home_pose, 3):
            sim.set_pose(truth)
            gt = sim.plate_pose()
            meas = {n: measurement_from_detection(
                n, detect_marker(sim.render(n), DetectorConfig()))
                for n in platform.cameras.names}
            r = est.estimate(meas)
            assert r.valid, r.reason
            t, a = gt.distance_to(r.pose)
            assert t < 3e-4 and a < np.radians(0.15), (t, np.degrees(a))
