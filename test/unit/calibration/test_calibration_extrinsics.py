"""Camera extrinsics from rendered images of the platform's markers at known leg lengths:
the poses must come out within 0.5 mm and 0.05 degree of the simulation's cameras."""

import os
from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml

from stewart_vision.calibration import CalibrationError
from stewart_vision.calibration.extrinsics import (SQUARE_PERMUTATIONS, envelope_calibration_poses,
                                                   estimate_camera_pose, home_extensions,
                                                   marker_observation, observations_from_images,
                                                   plate_poses_from_extensions)
from stewart_vision.camera.model import load_extrinsics, save_camera_info
from stewart_vision.camera.rig import nominal_camera_poses
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.sim.lens import DistortedSimulationCameras, WEBCAM_DISTORTION
from stewart_vision.geometry.platform import load_platform
from stewart_vision.sim.simulation import PlatformSimulation
from stewart_vision.tools import calibrate_extrinsics

W, H = 640, 480
N_POSES = 16
MAX_POSITION_M = 0.5e-3
MAX_ANGLE_RAD = np.radians(0.05)


def _capture(distorted: bool):
    """Drive the platform (kinematically) to the leg extensions of N_POSES calibration poses
    (home first); plate poses come from FK of those extensions, as on the real platform."""
    platform = load_platform()
    poses = envelope_calibration_poses(platform, N_POSES, np.random.default_rng(1))
    extensions = np.array([inverse_kinematics(platform, p).extensions_m[0] for p in poses])
    plate_poses = plate_poses_from_extensions(platform, extensions)
    with PlatformSimulation(platform, W, H) as sim:
        truth = sim.cameras()
        lens = DistortedSimulationCameras(sim, WEBCAM_DISTORTION) if distorted else None
        cameras = lens.cameras() if lens else truth
        frames = {n: [] for n in platform.cameras.names}
        for i, pose in enumerate(plate_poses):
            sim.set_pose(pose)
            for name in platform.cameras.names:
                image = lens.render(name) if lens else sim.render(name)
                frames[name].append((f'{i:03d}.png', image))
        if lens:
            lens.close()
    intrinsics = {n: replace(c, pose=None) for n, c in cameras.items()}
    return platform, extensions, plate_poses, truth, intrinsics, frames


@pytest.fixture(scope='module')
def pinhole_capture():
    return _capture(False)


@pytest.fixture(scope='module')
def distorted_capture():
    return _capture(True)


def _calibrate(capture, n=None):
    platform, _, plate_poses, truth, intrinsics, frames = capture
    prior = nominal_camera_poses(platform)
    out = {}
    for index, name in enumerate(platform.cameras.names):
        obs, skipped = observations_from_images(platform, intrinsics[name], index,
                                                frames[name][:n], plate_poses[:n])
        assert not skipped
        out[name] = estimate_camera_pose(intrinsics[name], obs, prior[name])
    return out


@pytest.mark.parametrize('capture', ['pinhole_capture', 'distorted_capture'])
def test_several_known_poses_give_the_camera_poses(capture, request):
    capture = request.getfixturevalue(capture)
    truth = capture[3]
    for name, result in _calibrate(capture).items():
        dp, da = result.pose.distance_to(truth[name].pose)
        print(f'{result.summary()}\n  error {1e3 * dp:.4f} mm, {np.degrees(da):.5f} deg')
        assert dp < MAX_POSITION_M and da < MAX_ANGLE_RAD
        assert not result.ambiguous
        assert result.rms_px < 0.1 and result.max_px < 0.3
        assert np.max(result.std_position_m) < 0.1e-3


def test_home_pose_alone_is_ambiguous_and_weak(pinhole_capture):
    """One head-on square: the 4-fold symmetry is resolved by the designed rig (prior), and
    the stated uncertainty says that tilt is weakly determined."""
    truth = pinhole_capture[3]
    for name, result in _calibrate(pinhole_capture, 1).items():
        dp, da = result.pose.distance_to(truth[name].pose)
        assert result.ambiguous
        assert dp < 2e-3 and da < np.radians(0.5)      # right pose, but not to 0.05 degree
        assert np.degrees(np.max(result.std_rotation_rad)) > 0.05


def test_corner_order_and_flip_do_not_matter():
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        truth = sim.cameras()
    rng = np.random.default_rng(3)
    poses = envelope_calibration_poses(platform, 6, rng)
    for index, name in enumerate(platform.cameras.names):
        camera = replace(truth[name], pose=None)
        obs = []
        for k, pose in enumerate(poses):
            px = truth[name].project(platform.marker_corners_base(pose)[index])
            perm = SQUARE_PERMUTATIONS[rng.integers(8)]
            obs.append(marker_observation(platform, index, pose, px[list(perm)], str(k)))
        result = estimate_camera_pose(camera, obs, prior=None)
        dp, da = result.pose.distance_to(truth[name].pose)
        assert dp < 1e-7 and da < 1e-7 and result.rms_px < 1e-4


def test_leg_lengths_that_do_not_assemble_are_refused():
    platform = load_platform()
    with pytest.raises(CalibrationError, match='pose 0'):
        plate_poses_from_extensions(platform, [[0.0, 0.14, 0.0, 0.14, 0.0, 2.0]])
    home = plate_poses_from_extensions(platform, home_extensions(platform))[0]
    assert home.distance_to(platform.home_pose)[0] < 1e-9


def test_cli_writes_loadable_accurate_extrinsics(tmp_path, distorted_capture, capsys):
    platform, extensions, _, truth, intrinsics, frames = distorted_capture
    args = ['--intrinsics']
    for name, camera in intrinsics.items():
        save_camera_info(camera, str(tmp_path / f'{name}.yaml'))
        args.append(f'{name}={tmp_path / name}.yaml')
    args.append('--images')
    for name, views in frames.items():
        folder = tmp_path / name
        folder.mkdir()
        for file, rgb in views:
            cv2.imwrite(str(folder / file), rgb[..., ::-1])
        args.append(f'{name}={folder}')
    with open(tmp_path / 'legs.yaml', 'w') as f:
        yaml.safe_dump({'extensions_m': extensions.tolist()}, f)
    out = tmp_path / 'extrinsics.yaml'
    args += ['--legs', str(tmp_path / 'legs.yaml'), '-o', str(out)]
    code = calibrate_extrinsics.main(args)
    assert code == 0, capsys.readouterr().err
    poses = load_extrinsics(str(out))
    assert set(poses) == set(platform.cameras.names)
    for name, pose in poses.items():
        dp, da = pose.distance_to(truth[name].pose)
        assert dp < MAX_POSITION_M and da < MAX_ANGLE_RAD


def test_cli_missing_input_is_exit_2_with_one_line(tmp_path, capsys):
    code = calibrate_extrinsics.main([
        '--intrinsics', f'camera_a={tmp_path / "a.yaml"}', '--images',
        f'camera_a={tmp_path}', '-o', str(tmp_path / 'e.yaml')])
    err = capsys.readouterr().err
    assert code == 2 and err.count('\n') == 1 and 'does not exist' in err
    assert not os.path.exists(tmp_path / 'e.yaml')


def test_a_board_on_the_plate_at_home_pins_down_the_camera():
    """Home pose only, as in the user's first step, plus a chessboard laid on the plate beside
    marker A: many points at known positions fix the tilt that one square cannot."""
    from stewart_vision.calibration.board_scene import ChessboardSpec
    from stewart_vision.calibration.extrinsics import board_observation
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.geometry.pose import Pose
    platform = load_platform()
    camera = nominal_cameras(platform, W, H)['camera_a']
    board = ChessboardSpec(5, 4, 0.01)
    # Board on the plate top, centred 3 cm inboard of A, turned by 20 degrees; its z points
    # into the plate (the printed side faces up, towards the camera).
    a = platform.marker_centres_plate()[0]
    t_plate_board = Pose.from_matrix(
        Pose.from_rpy(0, 0, 0, np.pi, 0, 0.35).rotation,
        a + [-0.02, -0.045, -0.000002])
    home = platform.home_pose
    rng = np.random.default_rng(2)
    pts = home.compose(t_plate_board).transform(board.object_points())
    corners = camera.project(pts) + rng.normal(0, 0.03, (len(pts), 2))
    square = camera.project(platform.marker_corners_base(home)[0]) + rng.normal(0, 0.03, (4, 2))
    observations = [marker_observation(platform, 0, home, square, 'square'),
                    board_observation(home, t_plate_board, board.object_points(), corners,
                                      'board')]
    intrinsics = replace(camera, pose=None)
    result = estimate_camera_pose(intrinsics, observations, nominal_camera_poses(platform)[
        'camera_a'])
    dp, da = result.pose.distance_to(camera.pose)
    assert not result.ambiguous
    assert dp < MAX_POSITION_M and da < MAX_ANGLE_RAD
    # The square alone, same noise: far weaker.
    alone = estimate_camera_pose(intrinsics, observations[:1],
                                 nominal_camera_poses(platform)['camera_a'])
    assert alone.pose.distance_to(camera.pose)[1] > da


def _board_on_plate_image(camera, spec, plate_pose, t_plate_board, px_per_m=8000.0):
    """Exact pinhole view of a chessboard lying on the plate (grey RGB), area-sampled."""
    margin = 1
    cols, rows = spec.cols + 1 + 2 * margin, spec.rows + 1 + 2 * margin
    side = int(round(spec.square_m * px_per_m))
    flat = np.full((rows * side, cols * side), 255, np.uint8)
    for j in range(margin, rows - margin):
        for i in range(margin, cols - margin):
            if (i + j) % 2 == 0:
                flat[j * side:(j + 1) * side, i * side:(i + 1) * side] = 0
    # Flat-image pixel (u, v) -> board frame (m): the first inner corner is at
    # ((margin + 1) * side - 0.5, ...) in pixel-centre coordinates.
    o = (margin + 1) * side - 0.5
    to_board = np.array([[1 / px_per_m, 0, -o / px_per_m], [0, 1 / px_per_m, -o / px_per_m],
                         [0, 0, 1]])
    t = camera.pose.inverse().compose(plate_pose).compose(t_plate_board)
    r = t.rotation
    hom = camera.k @ np.column_stack([r[:, 0], r[:, 1], t.position]) @ to_board
    s = np.array([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]])
    big = cv2.warpPerspective(flat, s @ hom, (4 * camera.width, 4 * camera.height),
                              flags=cv2.INTER_LINEAR, borderValue=128)
    return cv2.cvtColor(cv2.resize(big, (camera.width, camera.height),
                                   interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2RGB)


def test_cli_board_on_the_plate_with_the_home_pose_only(tmp_path, capsys):
    from stewart_vision.calibration.board_scene import ChessboardSpec
    from stewart_vision.geometry.pose import Pose
    platform = load_platform()
    spec = ChessboardSpec(8, 5, 0.01)
    a = platform.marker_centres_plate()[0]
    # Printed side up (roll = pi), beside marker A.
    pose_args = [a[0] - 0.11, a[1] + 0.01, a[2], np.pi, 0.0, 0.0]
    t_plate_board = Pose.from_rpy(*pose_args)
    with PlatformSimulation(platform, W, H) as sim:
        truth = sim.camera_model('camera_a')
        (tmp_path / 'markers').mkdir()
        (tmp_path / 'board').mkdir()
        cv2.imwrite(str(tmp_path / 'markers' / '000.png'), sim.render('camera_a')[..., ::-1])
    cv2.imwrite(str(tmp_path / 'board' / '000.png'),
                _board_on_plate_image(truth, spec, platform.home_pose, t_plate_board))
    save_camera_info(replace(truth, pose=None), str(tmp_path / 'a.yaml'))
    common = ['--intrinsics', f'camera_a={tmp_path / "a.yaml"}',
              '--images', f'camera_a={tmp_path / "markers"}']
    out = tmp_path / 'extrinsics.yaml'
    code = calibrate_extrinsics.main(
        common + ['--board-images', f'camera_a={tmp_path / "board"}', '--board', '8x5',
                  '--square-mm', '10', '--board-pose', *[str(v) for v in pose_args],
                  '-o', str(out)])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert 'AMBIGUOUS' not in printed.out
    dp, da = load_extrinsics(str(out))['camera_a'].distance_to(truth.pose)
    assert dp < MAX_POSITION_M and da < MAX_ANGLE_RAD
    # Without --board-pose the board cannot be placed: a usage error.
    code = calibrate_extrinsics.main(
        common + ['--board-images', f'camera_a={tmp_path / "board"}', '-o', str(out)])
    assert code == 2 and '--board-pose' in capsys.readouterr().err
