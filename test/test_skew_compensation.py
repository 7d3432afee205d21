"""Time-skew compensation against a closed-form constant-velocity motion (no ROS)."""

import numpy as np

from stewart_vision.estimation.motion import (ConstantVelocityModel, SkewCompensatedFusion,
                                              Twist, predict)
from stewart_vision.estimation.multiview import MultiviewEstimator
from stewart_vision.estimation.types import synthetic_measurements
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.pose import Pose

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


def test_identity_motions_take_the_plain_fit(platform, cameras):
    est = MultiviewEstimator(platform, cameras)
    pose = truth(platform, 1000 * MS)
    meas = synthetic_measurements(platform, cameras, pose)
    ident = {c: Pose(np.zeros(3)) for c in cameras}
    a, b = est.estimate(meas), MultiviewEstimator(platform, cameras).estimate(meas, ident)
    assert a.valid and b.valid
    np.testing.assert_array_equal(a.pose.position, b.pose.position)
