"""The paper's method (section 2.3.1), calibrated in sim-free synthetic mode, against known poses.

Tolerances are the method's own (see stewart_vision/estimation/paper.py, "Accuracy"), far looser
than the multiview fit's.
"""

import numpy as np
import pytest

from stewart_vision.calibration.paper import (calibrate_paper_from_records,
                                              calibrate_paper_method, sweep_poses,
                                              synthetic_measure_fn)
from stewart_vision.estimation.paper import (PaperCalibration, PaperMethodEstimator,
                                             diagonal_centre)
from stewart_vision.geometry.pose import Pose
from stewart_vision.estimation.methods import METHODS
from stewart_vision.estimation.types import (MarkerMeasurement, measurement_from_detection,
                                             synthetic_measurements)


@pytest.fixture(scope='module')
def calibration(platform, cameras):
    return calibrate_paper_method(platform, synthetic_measure_fn(platform, cameras))


@pytest.fixture()
def estimator(platform, calibration, cameras):
    return PaperMethodEstimator(platform, calibration, cameras=cameras)


def errors(platform, cameras, est, poses, noise=0.0, rng=None):
    out = []
    for truth in poses:
        r = est.estimate(synthetic_measurements(platform, cameras, truth, noise, rng))
        assert r.valid, r.reason
        out.append(truth.distance_to(r.pose))
    return np.array(out)


def test_calibration_values(platform, cameras, calibration):
    assert calibration.cameras == platform.cameras.names
    k = calibration.home_index
    assert calibration.heights_m[k] == 0.0
    # The "0" point is where the camera sees its marker at home: the image centre (nominal rig).
    for i, n in enumerate(platform.cameras.names):
        np.testing.assert_allclose(calibration.zero_px[i, k], cameras[n].k[:2, 2], atol=1e-9)
        # px/mm of a pinhole at the marker's distance.
        f = cameras[n].k[0, 0]
        assert calibration.gain_px_per_mm[i, k] == pytest.approx(
            f / platform.cameras.height_above_marker_m * 1e-3, rel=1e-9)
        # A camera looking down mirrors the image: an orthonormal matrix with det -1.
        u = calibration.image_to_base[i]
        np.testing.assert_allclose(u @ u.T, np.eye(2), atol=1e-9)
        assert np.linalg.det(u) == pytest.approx(-1.0)
        assert np.all(np.diff(calibration.sqrt_area_px[i]) > 0)   # higher is larger


def test_exact_zero_at_home(platform, cameras, estimator):
    r = estimator.estimate(synthetic_measurements(platform, cameras, platform.home_pose))
    assert r.valid
    t, a = platform.home_pose.distance_to(r.pose)
    assert t < 1e-12 and a < 1e-12
    tri = estimator.last_triangle
    assert tri['a_x'] == 0.0 and tri['a_y'] == 0.0 and abs(tri['a_z']) < 1e-12


@pytest.mark.parametrize('axis', [0, 1, 2])
@pytest.mark.parametrize('sign', [1, -1])
def test_sign_of_single_axis_tilts(platform, cameras, estimator, axis, sign):
    for angle in (0.01, 0.05, 0.12):
        rpy = np.zeros(3)
        rpy[axis] = sign * angle
        truth = Pose.from_rpy(*platform.home_pose.position, *rpy)
        r = estimator.estimate(synthetic_measurements(platform, cameras, truth))
        assert r.valid
        got = r.pose.rpy()
        assert np.sign(got[axis]) == sign
        np.testing.assert_allclose(got, rpy, atol=2e-5)
        assert truth.distance_to(r.pose)[0] < 1e-4


def test_small_motions(platform, cameras, estimator):
    rng = np.random.default_rng(1)
    e = errors(platform, cameras, estimator,
               platform.envelope.sample(rng, platform.home_pose, 60, fraction=0.3))
    assert np.max(e[:, 0]) < 0.06e-3           # m
    assert np.max(e[:, 1]) < np.radians(0.01)   # rad


def test_whole_envelope(platform, cameras, estimator):
    rng = np.random.default_rng(2)
    e = errors(platform, cameras, estimator, platform.envelope.sample(rng, platform.home_pose, 80))
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 0.04e-3 and np.max(e[:, 0]) < 0.15e-3
    assert np.sqrt(np.mean(e[:, 1] ** 2)) < np.radians(0.06)
    assert np.max(e[:, 1]) < np.radians(0.5)   # arccos near zero tilt: see the module doc


def test_with_corner_noise(platform, cameras, estimator):
    rng = np.random.default_rng(3)
    e = errors(platform, cameras, estimator,
               platform.envelope.sample(rng, platform.home_pose, 60), 0.02, rng)
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 0.1e-3
    assert np.sqrt(np.mean(e[:, 1] ** 2)) < np.radians(0.2)


def test_centroid_reading_is_worse_but_sane(platform, calibration, cameras):
    est = PaperMethodEstimator(platform, calibration, cameras=cameras, centre='centroid')
    rng = np.random.default_rng(4)
    e = errors(platform, cameras, est, platform.envelope.sample(rng, platform.home_pose, 40, 0.3))
    assert np.max(e[:, 0]) < 1e-3 and np.max(e[:, 1]) < np.radians(1.0)


def test_diagonal_centre_is_projected_centre(platform, cameras):
    truth = Pose.from_rpy(0.01, 0.02, 0.26, 0.12, -0.1, 0.05)
    meas = synthetic_measurements(platform, cameras, truth)
    centres = truth.transform(platform.marker_centres_plate())
    for i, n in enumerate(platform.cameras.names):
        np.testing.assert_allclose(diagonal_centre(meas[n].corners, None),
                                   cameras[n].project(centres[i][None])[0], atol=1e-8)


def test_yaml_round_trip(tmp_path, platform, cameras, calibration):
    path = str(tmp_path / 'paper.yaml')
    calibration.save(path)
    loaded = PaperCalibration.load(path)
    for name in ('heights_m', 'zero_px', 'gain_px_per_mm', 'sqrt_area_px', 'image_to_base'):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(calibration, name))
    est = METHODS['paper'](platform, None, paper_calibration_file=path)
    truth = Pose.from_rpy(0.01, 0.0, 0.25, 0.0, 0.05, 0.0)
    r = est.estimate(synthetic_measurements(platform, cameras, truth))
    assert r.valid and truth.distance_to(r.pose)[0] < 1e-4
    with pytest.raises(ValueError):
        PaperCalibration.load(str(tmp_path / 'missing.yaml'))


def test_calibration_from_recorded_heights_only(platform, cameras):
    """A real rig's sweep: X/Y moves at home height, then only heights (no moves)."""
    measure = synthetic_measure_fn(platform, cameras)
    home = platform.home_pose
    records = [(p, measure(p)) for p in sweep_poses(platform, [0.0], 0.01)]
    for h in np.linspace(-0.05, 0.05, 21):
        if h != 0:
            p = Pose(home.position + [0, 0, h])
            records.append((p, measure(p)))
    cal = calibrate_paper_from_records(platform, records)
    assert len(cal.heights_m) == 21
    est = PaperMethodEstimator(platform, cal)
    rng = np.random.default_rng(5)
    e = errors(platform, cameras, est, platform.envelope.sample(rng, home, 30, 0.5))
    assert np.max(e[:, 0]) < 0.2e-3 and np.max(e[:, 1]) < np.radians(0.1)
    with pytest.raises(ValueError):        # no X/Y moves at home: gain unknown
        calibrate_paper_from_records(platform, records[5:])


def test_rejections_never_raise(platform, cameras, estimator):
    good = synthetic_measurements(platform, cameras, platform.home_pose)
    missing = dict(good)
    missing['camera_b'] = MarkerMeasurement('camera_b', None, None, 0.0)
    r = estimator.estimate(missing)
    assert not r.valid and 'all three' in r.reason
    nan = dict(good)
    nan['camera_a'] = MarkerMeasurement('camera_a', None, np.array([np.nan, 1.0]), 100.0)
    assert not estimator.estimate(nan).valid
    zero = dict(good)
    zero['camera_c'] = MarkerMeasurement('camera_c', None, np.array([1.0, 1.0]), 0.0)
    assert not estimator.estimate(zero).valid
    assert not estimator.estimate({}).valid and not estimator.estimate(None).valid
    high = Pose.from_rpy(0, 0, platform.home_height_m + 0.09, 0, 0, 0)
    r = estimator.estimate(synthetic_measurements(platform, cameras, high))
    assert not r.valid and 'workspace' in r.reason
    assert estimator.estimate(good).valid


def test_rendered_sweep_and_estimate(platform):
    """Calibrate in the simulator (rendered, detected) and estimate two rendered poses."""
    from stewart_vision.detection.config import DetectorConfig
    from stewart_vision.detection.detector import detect_marker
    from stewart_vision.calibration.paper import simulation_measure_fn
    from stewart_vision.sim.simulation import PlatformSimulation
    with PlatformSimulation(platform, 320, 240) as sim:
        cal = calibrate_paper_method(platform, simulation_measure_fn(sim),
                                     heights_m=np.linspace(-0.05, 0.05, 11))
        est = PaperMethodEstimator(platform, cal, cameras=sim.cameras())
        for truth in (Pose.from_rpy(0.01, -0.005, 0.26, 0.06, -0.04, 0.03),
                      Pose.from_rpy(-0.01, 0.01, 0.24, -0.05, 0.06, -0.02)):
            sim.set_pose(truth)
            meas = {n: measurement_from_detection(
                n, detect_marker(sim.render(n), DetectorConfig()))
                for n in platform.cameras.names}
            r = est.estimate(meas)
            assert r.valid, r.reason
            t, a = sim.plate_pose().distance_to(r.pose)
            assert t < 1e-3 and a < np.radians(1.0), (t, np.degrees(a))
