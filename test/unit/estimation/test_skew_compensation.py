"""Time-skew compensation against closed-form motions of the plate (no ROS)."""

import numpy as np
import pytest

from stewart_vision.estimation import multiview_kernels as kernels
from stewart_vision.estimation.motion import (MAX_LACK_OF_FIT, ConstantVelocityModel,
                                              SkewCompensatedFusion, Twist, age_weights,
                                              predict)
from stewart_vision.estimation.multiview import MultiviewEstimator
from stewart_vision.estimation.types import synthetic_measurements
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.pose import Pose, rotation_vector_to_matrix

MS = 1_000_000
V = np.array([0.05, -0.03, 0.02])        # m/s
W = np.array([0.2, -0.1, 0.3])           # rad/s
PHASES = {'camera_a': 0, 'camera_b': 11 * MS, 'camera_c': 23 * MS}
PERIOD = 33 * MS


def truth(platform, t_ns, scale=1.0):
    """The plate under a constant twist (closed form) from a pose near home at t = 1 s."""
    start = Pose.from_rpy(*(platform.home_pose.position + [0.002, -0.001, 0.003]),
                          0.01, -0.02, 0.015)
    return predict(start, Twist(V * scale, W * scale), (t_ns - 1000 * MS) * 1e-9)


def skewed_set(platform, cameras, k, noise_px, rng, scale):
    stamps = {c: 1000 * MS + k * PERIOD + ph for c, ph in PHASES.items()}
    meas = {}
    for c, t in stamps.items():
        meas[c] = synthetic_measurements(platform, {c: cameras[c]}, truth(platform, t, scale),
                                         noise_px, rng)[c]
    return meas, stamps, max(stamps.values())


def leg_error(platform, pose, ref):
    return np.abs(inverse_kinematics(platform, pose).extensions_m[0]
                  - inverse_kinematics(platform, ref).extensions_m[0]).max()


def run(platform, cameras, compensate, noise_px=0.0, skew=True, sets=15, seed=0, scale=1.0):
    """Leg errors (m; NaN where the fit was rejected) of ``sets`` frame sets."""
    rng = np.random.default_rng(seed)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras), compensate)
    errors, twists = [], []
    for k in range(sets):
        meas, stamps, ref = skewed_set(platform, cameras, k, noise_px, rng, scale)
        if not skew:
            meas = synthetic_measurements(platform, cameras, truth(platform, ref, scale),
                                          noise_px, rng)
            stamps = {c: ref for c in stamps}
        result, twist = fusion.fuse(meas, stamps, ref)
        errors.append(leg_error(platform, result.pose, truth(platform, ref, scale))
                      if result.valid else np.nan)
        twists.append(twist)
    return np.array(errors), twists, fusion


def test_constant_velocity_model_recovers_the_twist(platform):
    model = ConstantVelocityModel(samples=5, horizon_s=0.3)
    for k in range(5):
        t = 1000 * MS + k * PERIOD
        model.add(t, truth(platform, t))
    tw = model.twist(1000 * MS + 4 * PERIOD)
    np.testing.assert_allclose(tw.angular, W, atol=1e-9)
    np.testing.assert_allclose(tw.linear, V, atol=1e-9)
    assert model.twist(1000 * MS + 4 * PERIOD + 400 * MS) is None      # too old: unknown


def test_compensated_error_equals_the_static_error_and_is_far_below_uncompensated(
        platform, cameras):
    comp, twists, fusion = run(platform, cameras, True, sets=30)
    plain, _, _ = run(platform, cameras, False, sets=30)
    static, _, _ = run(platform, cameras, False, skew=False, sets=30)
    assert fusion.compensated
    # The first two sets (no twist yet) only seed the velocity model; from the third on the
    # sets are compensated, and the error falls geometrically to the static (no-skew) error.
    assert np.all(np.isnan(comp[:2])) and np.all(np.isfinite(comp[2:]))
    assert np.all(np.isfinite(static)) and static.max() < 1e-8
    assert comp[2:].max() < 1e-4 and comp[20:].max() < 3e-7
    # Uncompensated, 23 ms of 50 mm/s and 0.3 rad/s do not fit one rigid pose: every set is
    # rejected by the residual check or ~0.5 mm off.
    assert np.all(np.isnan(plain) | (plain > 3e-4)), plain
    np.testing.assert_allclose(twists[-1].linear, V, atol=1e-6)
    np.testing.assert_allclose(twists[-1].angular, W, atol=1e-5)


def test_with_corner_noise_compensation_reaches_the_static_accuracy(platform, cameras):
    slow = dict(noise_px=0.05, sets=40, seed=1, scale=0.2)   # 10 mm/s: plain fits stay valid
    comp, _, _ = run(platform, cameras, True, **slow)
    plain, _, _ = run(platform, cameras, False, **slow)
    static, _, _ = run(platform, cameras, False, skew=False, **slow)
    rms = {k: float(np.sqrt(np.mean(v[5:] ** 2)))
           for k, v in (('comp', comp), ('plain', plain), ('static', static))}
    assert rms['comp'] < 1.5 * rms['static'], rms
    assert rms['plain'] > 5 * rms['comp'], rms


A_LIN = np.array([0.3, -0.2, 0.15])      # m/s^2
A_ANG = 0.5                              # rad/s^2 about one fixed axis
TURN_S = 0.23                            # the velocity passes zero here, inside the envelope


def accelerating(platform, t_ns):
    """Closed form: the plate under constant linear acceleration and a rotation about one
    fixed axis with constant angular acceleration (so the rotations commute); (pose, linear
    velocity, angular velocity) at ``t_ns``."""
    dt = (t_ns - 1000 * MS) * 1e-9
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    start = Pose.from_rpy(*(platform.home_pose.position + [0.002, -0.001, 0.003]),
                          0.01, -0.02, 0.015)
    angle = A_ANG * (0.5 * dt ** 2 - TURN_S * dt)
    rot = rotation_vector_to_matrix(axis * angle) @ start.rotation
    position = start.position + A_LIN * (0.5 * dt ** 2 - TURN_S * dt)
    return (Pose.from_matrix(rot, position), A_LIN * (dt - TURN_S),
            axis * A_ANG * (dt - TURN_S))


def test_constant_acceleration_is_followed_exactly(platform, cameras):
    """The joint fit's model holds the acceleration: a velocity fitted as a line through the
    recent estimates lags it (by tens of micrometres of leg length here)."""
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    errors, twist_errors = [], []
    for k in range(20):
        stamps = {c: 1000 * MS + k * PERIOD + ph for c, ph in PHASES.items()}
        ref = max(stamps.values())
        meas = {c: synthetic_measurements(platform, {c: cameras[c]},
                                          accelerating(platform, t)[0])[c]
                for c, t in stamps.items()}
        result, twist = fusion.fuse(meas, stamps, ref)
        if k < 2:
            assert not result.valid     # the window is filling
            continue
        assert result.valid, result.reason
        truth_pose, v, w = accelerating(platform, ref)
        errors.append(leg_error(platform, result.pose, truth_pose))
        twist_errors.append((np.linalg.norm(twist.linear - v), np.linalg.norm(twist.angular - w)))
    assert max(errors) < 1e-6, errors                  # metres
    lin, ang = np.max(twist_errors, axis=0)
    assert lin < 1e-5 and ang < 1e-3, (lin, ang)       # m/s, rad/s


def test_a_jolt_restarts_the_window_and_is_never_published(platform, cameras):
    """A 2 mm jump between two sets does not fit the motion model: that set is refused and
    the window starts again from it; publishing resumes once its motion has predicted a set
    (the fourth: the third is the first full window's fit)."""
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    valid = []
    for k in range(12):
        stamps = {c: 1000 * MS + k * PERIOD + ph for c, ph in PHASES.items()}
        shift = np.array([0.002, 0.0, 0.0]) if k >= 6 else np.zeros(3)
        meas = {}
        for c, t in stamps.items():
            p = truth(platform, t, 0.2)
            meas[c] = synthetic_measurements(platform, {c: cameras[c]},
                                             Pose(p.position + shift, p.quaternion))[c]
        result, _ = fusion.fuse(meas, stamps, max(stamps.values()))
        valid.append(result.valid)
        if k == 6:
            assert 'restarted' in result.reason and 'rms residual' in result.reason, \
                result.reason
    assert valid == [False, False, True, True, True, True,
                     False, False, False, True, True, True], valid


def test_moving_plate_jacobian_matches_finite_differences(platform, cameras):
    est = MultiviewEstimator(platform, cameras)
    st = est._stack(tuple(platform.cameras.names) * 2)
    n = len(st['model'])
    dts = np.repeat(np.random.default_rng(0).uniform(-0.1, 0.0, n // 4), 4)
    home = platform.home_pose
    centre = home.position + 0.001
    motion = np.array([0.05, -0.03, 0.02, 0.02, -0.01, 0.03, 0.1, 0.2, -0.3, 0.1, 0.2, -0.15])

    def pixels(rot, t, m):
        px, jac = np.empty((n, 2)), np.empty((2 * n, 18))
        kernels.project(st['model'], st['rcb'], st['tcb'], st['kk'], st['cc'], st['d'],
                        st['distorted'], dts, rot, t, centre, m, px, jac, True)
        return px.ravel(), jac

    p0, jac = pixels(home.rotation, home.position, motion)
    for k in range(18):
        e = np.zeros(18)
        e[k] = 1e-7
        p1, _ = pixels(rotation_vector_to_matrix(e[3:6]) @ home.rotation, home.position + e[:3],
                       motion + e[6:])
        # The motion's angles are perturbed on the left (exp(d) exp(th), not exp(th + d)):
        # exact at th = 0, within |th| ~ 5e-3 here.
        np.testing.assert_allclose(jac[:, k], (p1 - p0) / 1e-7, rtol=0,
                                   atol=1e-2 * np.abs(jac[:, k]).max() + 1e-6)


def test_no_kernel_compiles_at_run_time(platform, cameras):
    """After warm_up, fusing triggered and skewed sets (start poses from Pose, whose rotation
    is a read-only array) compiles nothing: a new numba signature inside a callback stalls it
    for tens of seconds."""
    kernels.warm_up()
    names = ('project', 'levenberg_marquardt', 'best_orderings')
    before = {n: len(getattr(kernels, n).signatures) for n in names}
    run(platform, cameras, True, noise_px=0.02, sets=6)
    run(platform, cameras, True, noise_px=0.02, skew=False, sets=4)
    assert {n: len(getattr(kernels, n).signatures) for n in names} == before


# --- rolling shutter ----------------------------------------------------------------------
def rolling_measurement(platform, cameras, camera, stamp_ns, timing, scale):
    """Camera ``camera``'s corners with each corner seen at its own row's instant (closed form:
    the row of a corner depends on when it was seen, solved by fixed-point iteration)."""
    from stewart_vision.estimation.types import measurement_from_corners
    index = platform.cameras.names.index(camera)
    cam = cameras[camera]
    px = cam.project(platform.marker_corners_base(truth(platform, stamp_ns, scale))[index])
    for _ in range(8):
        seen = [truth(platform, stamp_ns + int(round(dt * 1e9)), scale)
                for dt in timing.offsets_s(px)]
        px = np.array([cam.project(platform.marker_corners_base(p)[index][i:i + 1])[0]
                       for i, p in enumerate(seen)])
    from stewart_vision.estimation.types import signed_area
    return measurement_from_corners(camera, px if signed_area(px) >= 0 else px[::-1])


def test_a_rolling_shutter_plate_at_constant_velocity_is_followed_to_the_static_error(
        platform, cameras):
    from stewart_vision.estimation.motion import RowTiming
    height = next(iter(cameras.values())).height
    for stamp_row, fraction in (('first', 0.0), ('middle', 0.5)):
        timing = RowTiming(0.033, height, fraction)
        rows = {c: timing for c in cameras}
        fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
        ignored = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
        errors, plain = [], []
        for k in range(20):
            stamp = 1000 * MS + k * PERIOD          # synchronised: one stamp per set
            meas = {c: rolling_measurement(platform, cameras, c, stamp, timing, 1.0)
                    for c in cameras}
            stamps = {c: stamp for c in cameras}
            result, twist = fusion.fuse(meas, stamps, stamp, rows)
            errors.append(leg_error(platform, result.pose, truth(platform, stamp))
                          if result.valid else np.nan)
            plain_result, _ = ignored.fuse(meas, stamps, stamp)
            plain.append(leg_error(platform, plain_result.pose, truth(platform, stamp))
                         if plain_result.valid else np.inf)     # (rejected: residual)
        errors = np.array(errors)
        # The first sets fill the motion window; then each corner at its row's instant gives
        # the static (noise-free) error, while a fit that ignores the readout is tens of
        # micrometres off or rejected for its residual.
        assert np.all(np.isnan(errors[:2])) and np.all(np.isfinite(errors[2:])), stamp_row
        assert errors[10:].max() < 1e-6, (stamp_row, errors)
        assert min(plain) > 2e-5, (stamp_row, plain)
        np.testing.assert_allclose(twist.linear, V, atol=1e-4)


def test_motion_faster_than_the_window_follows_is_refused_not_published(platform):
    """At 10 Hz the demo trajectory at 6x its speed (up to 1 Hz) is no cubic over the 0.8 s
    window: fits still meet the residual limit with poses millimetres off. The prediction
    check refuses nearly all of them (not every one: the first set of a window that filled
    from a start has no prediction to meet, and a bias the previous window shares passes)."""
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.sim.simulation import demo_pose
    cameras = nominal_cameras(platform, 640, 480)
    phases = {'camera_a': 0, 'camera_b': 40 * MS, 'camera_c': 80 * MS}

    def errors(max_prediction_m):
        fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras),
                                       max_prediction_m=max_prediction_m,
                                       max_lack_of_fit=float('inf'), weighting='never')
        out = []
        for k in range(40):
            stamps = {c: 1000 * MS + k * 100 * MS + ph for c, ph in phases.items()}
            meas = {c: synthetic_measurements(platform, {c: cameras[c]},
                                              demo_pose(platform, t * 1e-9, 0.32, 6.0), 0.1,
                                              np.random.default_rng(k))[c]
                    for c, t in stamps.items()}
            ref = max(stamps.values())
            result, _ = fusion.fuse(meas, stamps, ref)
            out.append(leg_error(platform, result.pose, demo_pose(platform, ref * 1e-9, 0.32, 6.0))
                       if result.valid else np.nan)
        return np.array(out)

    unchecked, checked = errors(float('inf')), errors(0.5e-3)
    assert np.isfinite(unchecked).sum() >= 10 and np.nanmax(unchecked) > 2e-3, unchecked
    assert np.isfinite(checked).sum() <= 2 and np.nanmax(checked) < 1e-3, checked


def sinusoid(platform, t_ns, frequency_hz, amplitude_m):
    """Closed form: the plate on a circle of ``amplitude_m`` at ``frequency_hz`` about home,
    rising and falling with it and tilting (2 rad per metre of amplitude) in step."""
    s, c = np.sin(2 * np.pi * frequency_hz * t_ns * 1e-9), np.cos(2 * np.pi * frequency_hz
                                                                    * t_ns * 1e-9)
    offset = amplitude_m * np.array([s, c, 0.3 * s])
    return Pose.from_rpy(*(platform.home_pose.position + offset),
                         *(amplitude_m * np.array([2.0 * s, -2.0 * c, s])))


def sinusoid_run(platform, frequency_hz, amplitude_m, sets=40, **options):
    """Three free-running 640x480 cameras at 10 Hz (14, 51 and 95 ms into the period, corner
    noise 0.02 px) on :func:`sinusoid`: per set (leg error m or NaN, reason, lack of fit)."""
    from stewart_vision.camera.rig import nominal_cameras
    cameras = nominal_cameras(platform, 640, 480)
    phases = {'camera_a': 51 * MS, 'camera_b': 95 * MS, 'camera_c': 14 * MS}
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras), **options)
    rng = np.random.default_rng(0)
    out = []
    for k in range(sets):
        stamps = {c: 1000 * MS + k * 100 * MS + ph for c, ph in phases.items()}
        meas = {c: synthetic_measurements(platform, {c: cameras[c]},
                                          sinusoid(platform, t, frequency_hz, amplitude_m),
                                          0.02, rng)[c] for c, t in stamps.items()}
        ref = max(stamps.values())
        result, _ = fusion.fuse(meas, stamps, ref)
        error = (leg_error(platform, result.pose, sinusoid(platform, ref, frequency_hz,
                                                           amplitude_m))
                 if result.valid else np.nan)
        out.append((error, result.reason, fusion.lack_of_fit))
    return out


def test_a_sinusoid_beyond_the_window_s_bandwidth_is_refused_with_the_reason(platform):
    """At 10 Hz the eight-set window spans 0.8 s. A plate on a 0.1 Hz sinusoid (within the
    demo's 0.17 Hz) is a cubic over it to well below the corner noise: every set from the
    third is published. At 0.4 Hz the cubic leaves a residual of the next order, which the
    lack-of-fit test finds: no set of a full window is published, with the reason; the
    prediction check is off here, so the test alone refuses them, and without it they are
    published more than twice as far off."""
    inf = float('inf')
    slow = sinusoid_run(platform, 0.1, 0.01, max_prediction_m=inf)
    assert all(np.isfinite(e) for e, _, _ in slow[2:]), [r for _, r, _ in slow]
    assert max(f for _, _, f in slow[4:]) < MAX_LACK_OF_FIT / 4
    fast = sinusoid_run(platform, 0.4, 0.01, max_prediction_m=inf)
    assert all(np.isnan(e) for e, _, _ in fast[8:]), [e for e, _, _ in fast]
    assert all('does not follow the plate over the window' in r for _, r, _ in fast[8:]), fast
    unchecked = sinusoid_run(platform, 0.4, 0.01, max_prediction_m=inf, max_lack_of_fit=inf)
    assert all(np.isfinite(e) for e, _, _ in unchecked[2:])

    def rms(run):
        return float(np.sqrt(np.mean([e ** 2 for e, _, _ in run[8:]])))
    assert rms(unchecked) > 2 * rms(slow), (rms(unchecked), rms(slow))


def test_the_lack_of_fit_of_noise_alone_is_about_one(platform, cameras):
    """A plate the cubic follows (a slow constant twist) seen with white corner noise: the
    lack-of-fit statistic is an F ratio of six over about 160 degrees of freedom, mean 1,
    99.99 % below 5: far below the refusal limit, so no set is refused for it."""
    rng = np.random.default_rng(5)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    stats = []
    for k in range(150):
        meas, stamps, ref = skewed_set(platform, cameras, k, 0.05, rng, 0.05)
        result, _ = fusion.fuse(meas, stamps, ref)
        if k >= 10:
            assert result.valid, (k, result.reason)
            stats.append(fusion.lack_of_fit)
    assert 0.8 < np.mean(stats) < 1.25 and max(stats) < 6, (np.mean(stats), max(stats))


def test_a_triggered_set_computes_no_lack_of_fit(platform, cameras, monkeypatch):
    """The test costs a QR of the joint fit's Jacobian; a triggered set's joint fit only gives
    the twist and is never refused for it, so it is not computed there (each skewed set,
    from the fourth, with the cubic, is)."""
    from stewart_vision.estimation import multiview
    calls = []
    original = multiview.snap_test
    monkeypatch.setattr(multiview, 'snap_test', lambda *a: calls.append(1) or original(*a))
    rng = np.random.default_rng(2)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    for k in range(10):
        ref = 1000 * MS + k * PERIOD
        meas = synthetic_measurements(platform, cameras, truth(platform, ref), 0.02, rng)
        result, twist = fusion.fuse(meas, {c: ref for c in cameras}, ref)
        assert result.valid and np.isnan(fusion.lack_of_fit)
    assert twist is not None and calls == []
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    for k in range(10):
        fusion.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))
    assert len(calls) == 7 and np.isfinite(fusion.lack_of_fit)


def test_auto_weights_the_images_by_age_only_while_the_window_shows_the_cubic_s_truncation(
        platform, monkeypatch):
    """The default weighting (auto): a slow sinusoid (0.1 Hz, the cubic follows it: mean lack
    of fit below 1) is fitted with every image the same in most sets; a faster one (0.25 Hz,
    lack of fit about 6, still below the refusal) with the age weights in every set of a full
    window (and, above 2, the short window); never weighs none."""
    from stewart_vision.estimation import motion
    weighted = []
    fuse = motion.SkewCompensatedFusion.fuse

    def recording(self, *args, **kwargs):
        out = fuse(self, *args, **kwargs)
        weighted.append(self.weighted)
        return out
    monkeypatch.setattr(motion.SkewCompensatedFusion, 'fuse', recording)

    def share(frequency_hz, weighting):
        weighted.clear()
        run = sinusoid_run(platform, frequency_hz, 0.01, weighting=weighting)
        assert all(np.isfinite(e) for e, _, _ in run[8:]), [r for _, r, _ in run]
        return float(np.mean(weighted[8:]))
    assert share(0.1, 'auto') < 0.3
    assert share(0.25, 'auto') == 1.0
    assert share(0.25, 'never') == 0.0


def test_the_hold_follows_a_set_whose_lack_of_fit_is_over_the_limit_whichever_check_refused_it(
        platform, cameras, monkeypatch):
    """The sets after one whose lack of fit is over the limit are refused while their window
    holds it, also when that set was refused first by the prediction check (before: the hold
    began only where the lack of fit refused the set, so its window's next sets, whose lack of
    fit dipped under the limit, were published)."""
    rng = np.random.default_rng(4)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    lacks = {10: 100.0}                       # set 10: lack of fit over the limit ...
    monkeypatch.setattr(SkewCompensatedFusion, '_lack_of_fit',
                        lambda self, *a: lacks.get(self._k, 0.5))
    original_miss = SkewCompensatedFusion._miss
    monkeypatch.setattr(SkewCompensatedFusion, '_miss', lambda self, predicted, pose: (
        1.0 if self._k == 10 else original_miss(self, predicted, pose)))   # ... and a miss
    reasons = {}
    for k in range(22):
        fusion._k = k
        result, _ = fusion.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))
        reasons[k] = result.reason
    assert 'prediction missed' in reasons[10]
    assert all('window holds the set of' in reasons[k] for k in range(11, 18)), reasons
    assert all(reasons[k] == '' for k in (9, 18, 19)), reasons    # set 10 left the window


def test_time_going_back_ends_the_hold_and_forgets_the_lacks_of_fit(platform, cameras,
                                                                    monkeypatch):
    """A clock that jumps back (a sim restart, a bag loop) starts the window over: the hold of
    a set refused before the jump and the lacks of fit that decide the auto weights are
    forgotten with it, so the new window's sets are published once it fills."""
    rng = np.random.default_rng(7)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras))
    monkeypatch.setattr(SkewCompensatedFusion, '_lack_of_fit',
                        lambda self, *a: 100.0 if self._k == 10 else 3.0)
    reasons, weighted = [], []
    for k in list(range(12)) + list(range(8)):          # the clock goes back after set 11
        fusion._k = k if len(reasons) < 12 else -1
        result, _ = fusion.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))
        reasons.append(result.reason)
        weighted.append(fusion.weighted)
    assert 'window holds the set of' in reasons[11] and weighted[11]     # lacks of 3 > 1.5
    assert 'filling' in reasons[12] and weighted[13:16] == [False] * 3   # none known yet
    assert all(r == '' for r in reasons[12 + 4:]), reasons[12:]


def test_a_weighted_set_whose_unweighted_cubic_does_not_fit_is_refused(
        platform, cameras, monkeypatch):
    """The lack of fit of a weighted set is the unweighted cubic's; where that fit fails (the
    window's corners are no cubic at all) the set is refused, not published with no test."""
    rng = np.random.default_rng(6)
    est = MultiviewEstimator(platform, cameras)
    fusion = SkewCompensatedFusion(est, weighting='always')
    fit_motion = est.fit_motion

    def failing_unweighted(observations, rot, t, motion, weights=None):
        fit = fit_motion(observations, rot, t, motion, weights)
        if weights is None and len(observations) >= 12:
            from stewart_vision.estimation.multiview import MotionFit
            from stewart_vision.estimation.types import rejected
            return MotionFit(rejected('joint fit: no convergence'), fit.motion, fit.centre)
        return fit
    monkeypatch.setattr(est, 'fit_motion', failing_unweighted)
    results = [fusion.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))[0]
               for k in range(10)]
    assert all(not r.valid and 'does not follow the plate over the window' in r.reason
               for r in results[3:]), [r.reason for r in results]


def test_a_weighting_that_is_not_one_of_the_three_is_refused_with_them(platform, cameras):
    with pytest.raises(ValueError, match=r"weighting = 'sometimes' is not one of "
                                         r"\['auto', 'always', 'never'\]"):
        SkewCompensatedFusion(MultiviewEstimator(platform, cameras), weighting='sometimes')


# --- age weights ---------------------------------------------------------------------------
def test_age_weights_are_the_tricube_of_the_age_over_the_span():
    np.testing.assert_allclose(age_weights([0.0, -0.45, 0.45, -0.9, -1.5], 0.9),
                               [1.0, (1 - 0.125) ** 3, (1 - 0.125) ** 3, 0.0, 0.0], atol=1e-15)
    assert age_weights([0.0, -0.5], 0.0) is None


def test_a_weighted_fit_ignores_a_zero_weight_and_a_common_scale(platform, cameras):
    """The weights are the factors of the squared residuals: a misdetection of weight 0 moves
    nothing (and its residual is not checked), and scaling every weight changes nothing."""
    est = MultiviewEstimator(platform, cameras)
    observations = []
    for k in range(6):
        t = 1000 * MS + k * PERIOD
        meas = synthetic_measurements(platform, cameras, truth(platform, t), 0.05,
                                      np.random.default_rng(k))
        corners = est.matched_corners(meas, platform.home_pose.rotation,
                                      platform.home_pose.position)
        observations += [(c, (t - 1000 * MS - 5 * PERIOD) * 1e-9, x) for c, x in corners.items()]
    ref = truth(platform, 1000 * MS + 5 * PERIOD)
    start = (ref.rotation, ref.position, np.zeros(18))
    weights = np.linspace(1.0, 0.3, len(observations))
    base = est.fit_motion(observations, *start, weights)
    assert base.estimate.valid, base.estimate.reason
    scaled = est.fit_motion(observations, *start, 4.0 * weights)
    np.testing.assert_allclose(scaled.estimate.pose.position, base.estimate.pose.position,
                               atol=1e-10)
    bad = list(observations) + [(observations[0][0], -0.2, observations[0][2] + 30.0)]
    ignored = est.fit_motion(bad, *start, np.append(weights, 0.0))
    assert ignored.estimate.valid, ignored.estimate.reason
    np.testing.assert_allclose(ignored.estimate.pose.position, base.estimate.pose.position,
                               atol=1e-10)
    assert not est.fit_motion(bad, *start, np.append(weights, 1.0)).estimate.valid


def test_free_running_10hz_cameras_follow_the_demo_trajectory_closer_with_age_weights(
        platform):
    """Three cameras at 10 Hz, 14, 51 and 95 ms into the period, see the demo trajectory
    (closed form: demo_pose, 0.05-0.17 Hz) without noise, so every error is the model's: a
    cubic over the 0.8 s of eight sets. Weighting the images by their age cuts it by more
    than a quarter (9.5 to 6.8 um RMS of leg over these 5 s). Exact corners make any
    truncation significant to the lack-of-fit test, so it is off here."""
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.sim.simulation import demo_pose
    cameras = nominal_cameras(platform, 1280, 960)
    phases = {'camera_a': 51 * MS, 'camera_b': 95 * MS, 'camera_c': 14 * MS}

    def errors(weight_span_s):
        fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras),
                                       weight_span_s=weight_span_s, weighting='always',
                                       max_lack_of_fit=float('inf'))
        out = []
        for k in range(60):
            stamps = {c: 1000 * MS + k * 100 * MS + ph for c, ph in phases.items()}
            meas = {c: synthetic_measurements(platform, {c: cameras[c]},
                                              demo_pose(platform, t * 1e-9))[c]
                    for c, t in stamps.items()}
            ref = max(stamps.values())
            result, _ = fusion.fuse(meas, stamps, ref)
            if k >= 8:
                assert result.valid, (k, result.reason)
                out.append(leg_error(platform, result.pose, demo_pose(platform, ref * 1e-9)))
        return np.array(out)

    equal, weighted = errors(0.0), errors(0.9)
    rms = {k: float(np.sqrt(np.mean(v ** 2))) for k, v in (('equal', equal),
                                                           ('weighted', weighted))}
    assert rms['weighted'] < 0.75 * rms['equal'], rms
    assert rms['weighted'] < 8e-6 and weighted.max() < 1.5e-5, (rms, weighted.max())


def test_a_span_shorter_than_the_window_counts_only_the_weighted_sets(platform, cameras):
    """With the age weights of a 50 ms span, every set older than the newest weighs nothing:
    the window holds one set's worth of images, too few for a twist (or for a skewed set), so
    nothing may be published as if the window were full."""
    rng = np.random.default_rng(3)
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras), weight_span_s=0.05,
                                   weighting='always')
    published = []
    for k in range(12):
        meas, stamps, ref = skewed_set(platform, cameras, k, 0.1, rng, 1.0)
        result, twist = fusion.fuse(meas, stamps, ref)
        assert twist is None or np.linalg.norm(twist.linear - V) < 0.01, (k, twist)
        if result.valid:
            published.append(k)
    assert published == [], published


@pytest.mark.parametrize('lack, weighted, short', [(1.0, False, False), (1.8, True, False),
                                                   (3.0, True, True)])
def test_auto_fits_the_newest_six_sets_only_while_the_window_s_lack_of_fit_is_above_two(
        platform, cameras, monkeypatch, lack, weighted, short):
    """auto: the age weights while the mean lack of fit of the window's earlier skewed sets is
    above 1.5, and above 2 the short window: the images of every set but the newest six weigh
    0 in the published fit. The lack of fit that decides (and refuses) is still that of the
    unweighted cubic over the whole window: a second fit with no weights on every weighted
    set (here a fit that leaves images out has a lack of fit of 100, which would refuse the
    set)."""
    from stewart_vision.estimation import multiview
    monkeypatch.setattr(multiview, 'snap_test', lambda r, j, dts, fitted: (
        lack if fitted == len(r) else 100.0))       # fitted < len(r): rows of weight 0
    est = MultiviewEstimator(platform, cameras)
    calls = []
    fit_motion = est.fit_motion
    monkeypatch.setattr(est, 'fit_motion', lambda obs, rot, t, motion, weights=None: (
        calls.append((len(obs), None if weights is None else np.array(weights)))
        or fit_motion(obs, rot, t, motion, weights)))
    fusion = SkewCompensatedFusion(est)
    rng = np.random.default_rng(8)
    for k in range(12):
        calls.clear()
        result, _ = fusion.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))
    assert result.valid, result.reason
    assert (fusion.weighted, fusion.shortened) == (weighted, short)
    assert calls[0][0] == 8 * 3                     # the window: eight sets of three images
    if not weighted:
        assert calls == [(24, None)]
        return
    published, check = calls
    assert check == (24, None)                      # the whole window, unweighted
    zero = published[1] == 0
    assert list(zero) == [short] * 6 + [False] * 18  # the oldest two sets, with short only
    for name, value in (('never', (False, False)), ('always', (True, False))):
        other = SkewCompensatedFusion(est, weighting=name)
        for k in range(12):
            other.fuse(*skewed_set(platform, cameras, k, 0.02, rng, 1.0))
        assert (other.weighted, other.shortened) == value
