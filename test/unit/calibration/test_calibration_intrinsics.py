"""Intrinsic calibration on MuJoCo-rendered chessboard images with the platform cameras' fovy
and size: K (and plumb_bob distortion, when rendered through a lens) must be recovered."""

import os
from dataclasses import replace

import cv2
import numpy as np
import pytest

from stewart_vision.calibration import CalibrationError
from stewart_vision.calibration.board_scene import BoardScene, ChessboardSpec, sample_board_poses
from stewart_vision.calibration.intrinsics import (BoardView, calibrate_images, select_views,
                                                   undistortion_error_px)
from stewart_vision.camera.model import load_camera_info
from stewart_vision.sim.lens import DistortingRenderer, WEBCAM_DISTORTION
from stewart_vision.geometry.platform import load_platform
from stewart_vision.sim.simulation import PlatformSimulation
from stewart_vision.tools import calibrate_intrinsics

W, H = 640, 480
BOARD = ChessboardSpec(8, 6, 0.02)
N_VIEWS = 25


@pytest.fixture(scope='module')
def truth():
    """The platform camera the board scene must match: PlatformSimulation's exact K."""
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        return replace(sim.cameras()['camera_a'], pose=None)


def _render_views(truth, distortion, seed):
    platform = load_platform()
    lens = replace(truth, d=distortion)
    with BoardScene.for_platform(platform, BOARD, W, H) as scene:
        assert np.allclose(scene.camera_model().k, truth.k, atol=1e-6)
        renderer = DistortingRenderer(scene.model, scene.data, 'camera', lens, 2) \
            if distortion is not None else None
        frames = []
        poses = sample_board_poses(BOARD, lens, N_VIEWS, np.random.default_rng(seed),
                                   distance_m=(0.2, 0.45), max_tilt_rad=0.8)
        for i, pose in enumerate(poses):
            scene.set_board_pose(pose)
            rgb = renderer.render() if renderer else scene.render()
            frames.append((f'view_{i:02d}.png', rgb))
        if renderer:
            renderer.close()
    return lens, frames


@pytest.fixture(scope='module')
def ideal_frames(truth):
    return _render_views(truth, None, 4)


@pytest.fixture(scope='module')
def distorted_frames(truth):
    return _render_views(truth, WEBCAM_DISTORTION, 4)


def _check_k(k, truth_k):
    assert abs(k[0, 0] / truth_k[0, 0] - 1) < 0.005
    assert abs(k[1, 1] / truth_k[1, 1] - 1) < 0.005
    assert abs(k[0, 2] - truth_k[0, 2]) < 2.0
    assert abs(k[1, 2] - truth_k[1, 2]) < 2.0


def test_pinhole_board_images_give_the_mujoco_intrinsics(truth, ideal_frames):
    _, frames = ideal_frames
    result = calibrate_images(frames, BOARD, 'camera_a')
    print(result.summary())
    _check_k(result.camera.k, truth.k)
    assert result.rms_px < 0.3
    assert len(result.per_view_rms_px) >= 20
    assert max(result.per_view_rms_px.values()) < 0.6
    assert np.all(np.abs(result.camera.d[:2]) < 0.02)     # no distortion rendered


def test_distortion_is_recovered(truth, distorted_frames):
    lens, frames = distorted_frames
    result = calibrate_images(frames, BOARD, 'camera_a')
    print(result.summary())
    _check_k(result.camera.k, truth.k)
    k1 = result.camera.d[0]
    assert abs(k1 / WEBCAM_DISTORTION[0] - 1) < 0.10
    # Where the board was (all but the outer 10 % of the image), undistorting with the
    # calibration puts pixels within 2.5 px (cx, cy errors included) of where the true lens
    # does, a few % of the distortion itself there.
    error = undistortion_error_px(result.camera, lens, margin_px=48)
    size = undistortion_error_px(replace(lens, d=None), lens, margin_px=48)
    print(f'undistortion error {error:.2f} px of a distortion of {size:.1f} px')
    assert error < 2.5 and error < 0.1 * size
    # Without the distortion terms the same views fit far worse.
    assert result.rms_px < 0.4


def test_near_duplicates_are_skipped_and_too_few_views_refused():
    base = np.array([[100.0 + 10 * i, 200.0] for i in range(6)])
    obj = np.zeros((6, 3))
    views = [BoardView('a', base, obj), BoardView('b', base + 0.5, obj),
             BoardView('c', base + 50, obj)]
    kept, skipped = select_views(views, W, H)
    assert [v.name for v in kept] == ['a', 'c']
    assert skipped[0][0] == 'b' and 'near-duplicate' in skipped[0][1]
    with pytest.raises(CalibrationError, match='usable board views'):
        calibrate_images([('x', np.full((H, W, 3), 128, np.uint8))], BOARD)


def test_cli_writes_a_loadable_accurate_yaml(tmp_path, truth, ideal_frames, capsys):
    _, frames = ideal_frames
    folder = tmp_path / 'frames'
    folder.mkdir()
    for name, rgb in frames:
        cv2.imwrite(str(folder / name), rgb[..., ::-1])
    out = tmp_path / 'camera_a.yaml'
    code = calibrate_intrinsics.main([str(folder), '-o', str(out), '--camera-name', 'camera_a',
                                      '--cols', '8', '--rows', '6', '--square-mm', '20'])
    assert code == 0, capsys.readouterr().err
    camera = load_camera_info(str(out))
    assert camera.name == 'camera_a' and (camera.width, camera.height) == (W, H)
    _check_k(camera.k, truth.k)
    assert 'RMS reprojection error' in capsys.readouterr().out


def test_cli_missing_input_is_exit_2_with_one_line(tmp_path, capsys):
    code = calibrate_intrinsics.main([str(tmp_path / 'nope'), '-o', str(tmp_path / 'x.yaml')])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and 'does not exist' in err
    assert not os.path.exists(tmp_path / 'x.yaml')


def test_cli_empty_folder_is_a_calibration_failure(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    code = calibrate_intrinsics.main([str(tmp_path / 'empty'), '-o', str(tmp_path / 'x.yaml')])
    assert code == 1
    assert 'no .png/.jpg images' in capsys.readouterr().err
