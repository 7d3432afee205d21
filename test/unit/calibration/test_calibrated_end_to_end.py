"""End to end through the ``file`` backend with calibration files made by the calibration tools
(calibrate_intrinsics on rendered chessboard views, calibrate_extrinsics on rendered
known-pose captures) instead of the simulation's exact camera models: the multiview leg-length
RMS error must stay within 2x of the figure with the exact calibration."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml

from stewart_vision.calibration.board_scene import BoardScene, ChessboardSpec, sample_board_poses
from stewart_vision.calibration.extrinsics import (envelope_calibration_poses,
                                                   plate_poses_from_extensions)
from stewart_vision.camera.model import load_camera_info, load_extrinsics
from stewart_vision.camera.sources import FileSource
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.sim.lens import (DistortedSimulationCameras, DistortingRenderer,
                                     WEBCAM_DISTORTION)
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.estimation.methods import make_estimator
from stewart_vision.estimation.types import measurement_from_detection
from stewart_vision.sim.simulation import PlatformSimulation
from stewart_vision.tools import calibrate_extrinsics, calibrate_intrinsics

W, H = 640, 480
BOARD = ChessboardSpec(8, 6, 0.02)
N_BOARD_VIEWS = 20
N_CALIBRATION_POSES = 12
N_TEST_POSES = 8
# The bar: the tools' calibration files may at most double the exact-calibration leg error.
MAX_RATIO = 2.0
DIST = (0.2, 0.45)
TILT = 0.8


def _write_png(path, rgb):
    assert cv2.imwrite(str(path), rgb[..., ::-1])


def _calibrate_intrinsics(tmp_path, platform, distortion):
    """The three cameras share one fovy and image size (the board scene renders with exactly
    that camera), so one intrinsic calibration serves all three: run the tool once."""
    folder = tmp_path / 'board'
    folder.mkdir()
    with BoardScene.for_platform(platform, BOARD, W, H) as scene:
        lens = replace(scene.camera_model(), d=distortion) if distortion is not None else None
        renderer = DistortingRenderer(scene.model, scene.data, 'camera', lens, 2) \
            if lens is not None else scene
        poses = sample_board_poses(BOARD, lens or scene.camera_model(), N_BOARD_VIEWS,
                                   np.random.default_rng(4), distance_m=DIST,
                                   max_tilt_rad=TILT)
        for i, pose in enumerate(poses):
            scene.set_board_pose(pose)
            _write_png(folder / f'view_{i:02d}.png', renderer.render())
        if lens is not None:
            renderer.close()
    out = tmp_path / 'intrinsics.yaml'
    code = calibrate_intrinsics.main([str(folder), '-o', str(out), '--camera-name', 'camera',
                                      '--cols', '8', '--rows', '6', '--square-mm', '20'])
    assert code == 0
    return out


def _calibrate_extrinsics(tmp_path, platform, render, intrinsics):
    """Known-pose captures: leg extensions of envelope poses, plate poses by FK (as on the
    real platform), one image per camera per pose; then the tool."""
    poses = envelope_calibration_poses(platform, N_CALIBRATION_POSES,
                                       np.random.default_rng(1))
    extensions = np.array([inverse_kinematics(platform, p).extensions_m[0] for p in poses])
    args = ['--intrinsics'] + [f'{n}={intrinsics}' for n in platform.cameras.names]
    args.append('--images')
    for name in platform.cameras.names:
        (tmp_path / 'capture' / name).mkdir(parents=True)
        args.append(f'{name}={tmp_path / "capture" / name}')
    for i, pose in enumerate(plate_poses_from_extensions(platform, extensions)):
        for name in platform.cameras.names:
            _write_png(tmp_path / 'capture' / name / f'{i:03d}.png', render(pose, name))
    legs = tmp_path / 'legs.yaml'
    legs.write_text(yaml.safe_dump({'extensions_m': extensions.tolist()}))
    out = tmp_path / 'extrinsics.yaml'
    code = calibrate_extrinsics.main(args + ['--legs', str(legs), '-o', str(out)])
    assert code == 0
    return out


def _leg_rms_m(platform, cameras, folders, truth_extensions):
    """Replay each camera's PNG folder with FileSource, detect, multiview-estimate, IK; RMS
    leg-extension error (m) against the ground-truth extensions."""
    estimator = make_estimator('multiview', platform, cameras)
    sources = {n: FileSource(str(folders[n]), loop=False) for n in cameras}
    errors = []
    for i, truth in enumerate(truth_extensions):
        measurements = {}
        for name, source in sources.items():
            image = source.read()
            assert image is not None and image.shape == (H, W, 3)
            det = detect_marker(image, DetectorConfig(), lens=cameras[name])
            measurements[name] = measurement_from_detection(name, det)
        est = estimator.estimate(measurements)
        assert est.valid, f'pose {i}: {est.reason}'
        errors.append(inverse_kinematics(platform, est.pose).extensions_m[0] - truth)
    for source in sources.values():
        assert source.read() is None
        source.close()
    return float(np.sqrt(np.mean(np.square(errors))))


@pytest.mark.parametrize('distortion', [None, WEBCAM_DISTORTION], ids=['pinhole', 'webcam_lens'])
def test_tool_calibration_keeps_leg_error_within_twice_exact(tmp_path, distortion):
    platform = load_platform()
    names = platform.cameras.names
    intrinsics = _calibrate_intrinsics(tmp_path, platform, distortion)
    with PlatformSimulation(platform, W, H) as sim:
        lens = DistortedSimulationCameras(sim, distortion) if distortion is not None else None
        exact = lens.cameras() if lens else sim.cameras()

        def render(pose, name):
            sim.set_pose(pose)
            return lens.render(name) if lens else sim.render(name)
        extrinsics = _calibrate_extrinsics(tmp_path, platform, render, intrinsics)
        # The file backend's input: a folder of PNG frames per camera.
        folders = {n: tmp_path / n for n in names}
        for folder in folders.values():
            folder.mkdir()
        truth = []
        poses = platform.envelope.sample(np.random.default_rng(7), platform.home_pose,
                                         N_TEST_POSES)
        for i, pose in enumerate(poses):
            for name in names:
                _write_png(folders[name] / f'{i:03d}.png', render(pose, name))
            truth.append(inverse_kinematics(platform, sim.plate_pose()).extensions_m[0])
        if lens:
            lens.close()
    camera_poses = load_extrinsics(str(extrinsics))
    calibrated = {n: load_camera_info(str(intrinsics), n).with_pose(camera_poses[n])
                  for n in names}
    for name in names:
        dp, da = calibrated[name].pose.distance_to(exact[name].pose)
        print(f'{name}: calibrated pose off by {1e3 * dp:.3f} mm, {np.degrees(da):.4f} deg; '
              f'fx {calibrated[name].k[0, 0]:.2f} vs {exact[name].k[0, 0]:.2f}')
    exact_rms = _leg_rms_m(platform, exact, folders, truth)
    calibrated_rms = _leg_rms_m(platform, calibrated, folders, truth)
    print(f'leg RMS error: exact calibration {1e3 * exact_rms:.4f} mm, '
          f'tool calibration {1e3 * calibrated_rms:.4f} mm')
    assert exact_rms < 0.02e-3
    assert calibrated_rms <= MAX_RATIO * exact_rms
