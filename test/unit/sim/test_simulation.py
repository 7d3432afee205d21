"""The generated MuJoCo model: it compiles, its physics keeps the kinematic loop closed, and its
cameras render where the published intrinsics say."""

import numpy as np
import pytest

from stewart_vision.camera.rig import nominal_cameras, required_fovy
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform
from stewart_vision.geometry.polygon import polygon_area_centroid
from stewart_vision.geometry.pose import Pose
from stewart_vision.sim.simulation import PlatformSimulation, demo_pose

PLATFORM = load_platform()


@pytest.fixture(scope='module')
def sim():
    s = PlatformSimulation(PLATFORM, 320, 240)
    yield s
    s.close()


def test_model_is_generated_from_the_description(sim):
    import mujoco
    m = sim.model
    assert m.nu == 6 and m.neq == 6 and m.ncam == 3
    for i in range(6):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f'leg_{i + 1}')
        assert np.allclose(m.jnt_range[jid], PLATFORM.stroke_m)
    # The cameras sit on the marker normals at home, height_above_marker_m above them.
    centres = PLATFORM.home_pose.transform(PLATFORM.marker_centres_plate())
    for name, centre in zip(PLATFORM.cameras.names, centres):
        pose = sim.camera_model(name).pose
        assert np.allclose(pose.position, centre + [0, 0, 0.2], atol=1e-9)
        assert np.allclose(pose.rotation[:, 2], [0, 0, -1], atol=1e-9)   # optical z down


def test_ground_truth_legs_equal_ik_of_ground_truth_pose_while_moving(sim):
    sim.set_pose(demo_pose(PLATFORM, 0.0))
    worst, moved = 0.0, 0.0
    start = sim.plate_pose()
    for k in range(3000):
        target = demo_pose(PLATFORM, sim.time + 0.001)
        sim.set_leg_targets(inverse_kinematics(PLATFORM, target).extensions_m[0])
        sim.step(0.001)
        if k % 25 == 0:
            truth = sim.plate_pose()
            ik = inverse_kinematics(PLATFORM, truth).extensions_m[0]
            worst = max(worst, np.max(np.abs(ik - sim.leg_extensions())))
            moved = max(moved, start.distance_to(truth)[0])
    assert moved > 0.005          # it really moved (m)
    assert worst < 1e-5           # loop closure, m
    # and it follows the demo trajectory (sag of the position servos under gravity: mm)
    assert sim.plate_pose().distance_to(demo_pose(PLATFORM, sim.time))[0] < 0.005


def marker_coverage(image, platform):
    """Independent of the detector: per-pixel fraction of marker colour."""
    img = image.astype(float)
    score = img[..., 1] - 0.5 * (img[..., 0] + img[..., 2])
    inside = np.percentile(score[score > 0.5 * score.max()], 50)
    return np.clip(score / inside, 0, 1)


@pytest.mark.parametrize('width,height', [(320, 240), (400, 300)])
def test_rendered_marker_lies_where_camera_info_projects_it(width, height):
    rng = np.random.default_rng(width)
    with PlatformSimulation(PLATFORM, width, height, supersample=2) as s:
        for pose in [PLATFORM.home_pose] + PLATFORM.envelope.sample(rng, PLATFORM.home_pose, 3):
            s.set_pose(pose)
            truth = s.plate_pose()
            for index, name in enumerate(PLATFORM.cameras.names):
                cam = s.camera_model(name)
                corners = cam.project(PLATFORM.marker_corners_base(truth)[index])
                area, centroid = polygon_area_centroid(corners)
                cov = marker_coverage(s.render(name), PLATFORM)
                v, u = np.mgrid[0:height, 0:width]
                measured_area = cov.sum()
                measured_centroid = np.array([(cov * u).sum(), (cov * v).sum()]) / measured_area
                # A half-pixel slip of the principal point would move the centroid 0.5 px.
                assert np.linalg.norm(measured_centroid - centroid) < 0.1
                assert abs(measured_area / area - 1) < 0.01


def test_camera_info_is_the_mujoco_camera_exactly(sim):
    cam = sim.camera_model('camera_a')
    fovy = required_fovy(PLATFORM, 320, 240)
    assert cam.k[1, 1] == pytest.approx(120 / np.tan(fovy / 2), rel=1e-9)
    assert (cam.k[0, 2], cam.k[1, 2]) == (159.5, 119.5)
    nominal = nominal_cameras(PLATFORM, 320, 240)['camera_a']
    assert np.allclose(nominal.k, cam.k) and np.allclose(nominal.pose.matrix(),
                                                         cam.pose.matrix(), atol=1e-9)


def test_field_of_view_keeps_markers_in_view_over_the_envelope(sim):
    rng = np.random.default_rng(5)
    for pose in PLATFORM.envelope.sample(rng, PLATFORM.home_pose, 200):
        for index, name in enumerate(PLATFORM.cameras.names):
            px = sim.camera_model(name).project(PLATFORM.marker_corners_base(pose)[index])
            assert np.all(px >= 0) and np.all(px[:, 0] <= 319) and np.all(px[:, 1] <= 239)


def test_unreachable_pose_and_bad_sizes_are_refused(sim):
    with pytest.raises(ValueError, match='stroke'):
        sim.set_pose(Pose([0, 0, 0.5]))
    with pytest.raises(ValueError):
        PlatformSimulation(PLATFORM, -1, 240)
    with pytest.raises(ValueError, match='unknown camera'):
        sim.render('camera_z')
