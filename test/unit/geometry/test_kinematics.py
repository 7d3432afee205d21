import numpy as np
import pytest

from stewart_vision.geometry.kinematics import forward_kinematics, inverse_kinematics
from stewart_vision.geometry.platform import load_platform, platform_from_dict
from stewart_vision.geometry.pose import Pose

PLATFORM = load_platform()


def paper_leg_lengths(platform, pose):
    """Eqs. 9-16 written out leg by leg, independently of the vectorised code."""
    out = []
    r, t = pose.rotation, pose.position
    for leg, joint in enumerate([0, 0, 1, 1, 2, 2]):
        a = platform.upper_joints_plate[joint]
        xa = r[0, 0] * a[0] + r[0, 1] * a[1] + r[0, 2] * a[2] + t[0]
        ya = r[1, 0] * a[0] + r[1, 1] * a[1] + r[1, 2] * a[2] + t[1]
        za = r[2, 0] * a[0] + r[2, 1] * a[1] + r[2, 2] * a[2] + t[2]
        xb, yb, zb = platform.lower_joints_base[leg]
        out.append(((xa - xb) ** 2 + (ya - yb) ** 2 + (za - zb) ** 2) ** 0.5)
    return np.array(out)


def test_geometry_is_the_described_3x3_platform():
    upper = PLATFORM.upper_joints_plate
    assert np.allclose(np.linalg.norm(upper[:, :2], axis=1), 0.15)
    sides = [np.linalg.norm(upper[i] - upper[(i + 1) % 3]) for i in range(3)]
    assert np.allclose(sides, 0.15 * np.sqrt(3))
    assert np.allclose(np.linalg.norm(PLATFORM.lower_joints_base[:, :2], axis=1), 0.25)


def test_ik_matches_the_paper_equations_leg_by_leg():
    rng = np.random.default_rng(1)
    poses = PLATFORM.envelope.sample(rng, PLATFORM.home_pose, 200)
    sol = inverse_kinematics(PLATFORM, poses)
    expected = np.array([paper_leg_lengths(PLATFORM, p) for p in poses])
    assert np.allclose(sol.lengths_m, expected, atol=1e-14)
    # Eqs. 17-22: extension = L - upper joint - lower joint - motor minimum length.
    offsets = 0.02 + 0.03 + 0.18
    assert np.allclose(sol.extensions_m, expected - offsets, atol=1e-14)


def test_home_pose_by_hand():
    # Leg 1: lower joint at 90-40 deg on r=0.25, upper joint A at 90 deg on r=0.15, h=0.25.
    lower = 0.25 * np.array([np.cos(np.radians(50)), np.sin(np.radians(50)), 0])
    upper = np.array([0, 0.15, 0.25])
    assert inverse_kinematics(PLATFORM, PLATFORM.home_pose).lengths_m[0, 0] == pytest.approx(
        np.linalg.norm(upper - lower), abs=1e-15)


def test_forward_kinematics_inverts_ik_over_many_poses():
    rng = np.random.default_rng(2)
    for pose in PLATFORM.envelope.sample(rng, PLATFORM.home_pose, 300):
        lengths = inverse_kinematics(PLATFORM, pose).lengths_m[0]
        result = forward_kinematics(PLATFORM, lengths)
        assert result.converged, result.message
        dp, da = pose.distance_to(result.pose)
        assert dp < 1e-9 and da < 1e-9


def test_forward_kinematics_reports_failure():
    result = forward_kinematics(PLATFORM, [1.0, 1.0, 1.0, 1.0, 1.0, 0.05])
    assert not result.converged and result.pose is None and 'no convergence' in result.message
    bad = forward_kinematics(PLATFORM, [np.nan] * 6)
    assert not bad.converged and 'finite' in bad.message


def test_workspace_check_flags_legs_outside_their_stroke():
    inside = inverse_kinematics(PLATFORM, PLATFORM.home_pose)
    assert inside.reachable.all()
    far = inverse_kinematics(PLATFORM, Pose([0, 0, 0.40]))
    assert not far.reachable[0] and not far.within_stroke[0].any()
    low = inverse_kinematics(PLATFORM, Pose([0, 0, 0.15]))
    assert not low.reachable[0]


def test_the_envelope_is_inside_the_stroke():
    rng = np.random.default_rng(3)
    assert inverse_kinematics(PLATFORM, PLATFORM.envelope.sample(
        rng, PLATFORM.home_pose, 2000)).reachable.all()


def test_pose_helpers_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(50):
        rpy = rng.uniform(-1, 1, 3)
        pose = Pose.from_rpy(*rng.uniform(-1, 1, 3), *rpy)
        assert np.allclose(pose.rpy(), rpy)
        assert np.allclose(Pose.from_matrix(pose.rotation, pose.position).quaternion,
                           pose.quaternion * np.sign(pose.quaternion[3]))
        ident = pose.compose(pose.inverse())
        assert np.allclose(ident.position, 0, atol=1e-12)
    with pytest.raises(ValueError):
        Pose([np.nan, 0, 0])


def test_the_hand_written_rotation_conversions_agree_with_scipy():
    from scipy.spatial.transform import Rotation
    from stewart_vision.geometry.pose import (matrix_to_quaternion, matrix_to_rotation_vector,
                                              quaternion_to_matrix, rotation_vector_to_matrix)
    rotations = Rotation.random(500, random_state=3)
    # The branches of Shepperd's method: near-identity, and half turns about each axis.
    special = Rotation.from_rotvec([[1e-9, 0, 0], [np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi],
                                    [np.pi - 1e-6, 1e-3, 0]])
    for r in list(rotations) + list(special):
        q = matrix_to_quaternion(r.as_matrix())
        want = r.as_quat()
        want = want if want[3] >= 0 else -want
        assert q[3] >= 0
        assert np.allclose(q, want, atol=1e-9) or np.allclose(q, -want, atol=1e-9)
        assert np.allclose(quaternion_to_matrix(r.as_quat()), r.as_matrix(), atol=1e-12)
        assert np.allclose(rotation_vector_to_matrix(r.as_rotvec()), r.as_matrix(), atol=1e-12)
        assert np.allclose(rotation_vector_to_matrix(matrix_to_rotation_vector(r.as_matrix())),
                           r.as_matrix(), atol=1e-9)


def test_bad_platform_descriptions_are_refused():
    import yaml
    with open(PLATFORM.source) as f:
        doc = yaml.safe_load(f)
    doc['platform']['stroke_m'] = [0.1, 0.05]
    with pytest.raises(ValueError, match='stroke_m'):
        platform_from_dict(doc)
    del doc['marker']
    with pytest.raises(ValueError, match='marker'):
        platform_from_dict(doc)
    with pytest.raises(ValueError, match='cannot read'):
        load_platform('/nonexistent/platform.yaml')


def test_leg_velocities_are_the_finite_differences_of_ik_along_a_random_twist():
    """dLb/dt of the leg Jacobian against central differences of IK on the rigid motion
    p(t) = p + v t, R(t) = exp([w] t) R (scipy's rotation vector, not the package's)."""
    from scipy.spatial.transform import Rotation
    from stewart_vision.geometry.kinematics import leg_velocities
    rng = np.random.default_rng(6)
    h = 1e-5
    for pose in PLATFORM.envelope.sample(rng, PLATFORM.home_pose, 50):
        v, w = rng.normal(0, 0.05, 3), rng.normal(0, 0.5, 3)

        def moved(t):
            rot = Rotation.from_rotvec(w * t).as_matrix() @ pose.rotation
            return Pose.from_matrix(rot, pose.position + v * t)
        fd = (inverse_kinematics(PLATFORM, moved(h)).extensions_m[0]
              - inverse_kinematics(PLATFORM, moved(-h)).extensions_m[0]) / (2 * h)
        got = leg_velocities(PLATFORM, pose, v, w)
        assert got.shape == (6,)
        assert np.abs(got - fd).max() < 1e-9, np.abs(got - fd).max()
        assert np.abs(fd).max() > 1e-3          # a real motion, not a zero against a zero
    with pytest.raises(ValueError, match='not finite'):
        leg_velocities(PLATFORM, PLATFORM.home_pose, [0, 0, float('nan')], [0, 0, 0])
