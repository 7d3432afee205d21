"""Rendering through a plumb_bob lens: image features land where the lens model projects them."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from stewart_vision.calibration.board_scene import BoardScene, ChessboardSpec, sample_board_poses
from stewart_vision.calibration.intrinsics import find_chessboard
from stewart_vision.sim.lens import (DistortedSimulationCameras, DistortingRenderer,
                                     WEBCAM_DISTORTION, ideal_rays)
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.sim.simulation import PlatformSimulation

W, H = 640, 480


def test_board_corners_follow_the_lens_model():
    platform = load_platform()
    board = ChessboardSpec(8, 6, 0.02)
    with BoardScene.for_platform(platform, board, W, H) as scene:
        lens = replace(scene.camera_model(), d=WEBCAM_DISTORTION)
        renderer = DistortingRenderer(scene.model, scene.data, 'camera', lens)
        fovy = float(scene.model.cam_fovy[0])
        for pose in sample_board_poses(board, lens, 3, np.random.default_rng(2)):
            scene.set_board_pose(pose)
            image = renderer.render()
            assert image.shape == (H, W, 3) and image.dtype == np.uint8
            found = find_chessboard(image, board)
            expected = lens.project_optical(pose.transform(board.object_points()))
            err = min((np.linalg.norm(f - expected, axis=1) for f in (found, found[::-1])),
                      key=np.max)
            # findChessboardCornersSB itself is only good to ~0.1-0.3 px (max ~1 px) on renders;
            # the marker test below checks the lens to 0.15 px.
            assert np.median(err) < 0.3 and err.max() < 1.5
            # The ideal pinhole image of the same board puts the corners elsewhere.
            moved = np.linalg.norm(scene.board_corners_px(pose) - expected, axis=1).max()
            assert moved > 3.0
        assert float(scene.model.cam_fovy[0]) == fovy     # restored after rendering
        renderer.close()


def test_render_covers_the_whole_image_without_black_borders():
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        cams = DistortedSimulationCameras(sim, WEBCAM_DISTORTION)
        image = cams.render('camera_a')
        assert image.shape == (H, W, 3)
        # Every sample of every output pixel falls inside the wider ideal render.
        r = cams._renderers['camera_a']
        assert r.render_fovy_deg > float(sim.model.cam_fovy[0])
        assert 0 <= r.map_x.min() and r.map_x.max() <= r.render_width - 1
        assert 0 <= r.map_y.min() and r.map_y.max() <= r.render_height - 1
        model = cams.cameras()['camera_a']
        assert np.allclose(model.d, WEBCAM_DISTORTION)
        assert model.pose.distance_to(sim.cameras()['camera_a'].pose)[0] == 0.0
        cams.close()


def test_marker_corners_in_distorted_view_match_projection():
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        pose = platform.envelope.sample(np.random.default_rng(5), platform.home_pose, 1, 0.8)[0]
        sim.set_pose(pose)
        cams = DistortedSimulationCameras(sim, WEBCAM_DISTORTION)
        for index, name in enumerate(platform.cameras.names):
            model = cams.cameras()[name]
            # a CameraModel is a detector lens (undistort_pixels / distort_pixels)
            det = detect_marker(cams.render(name), DetectorConfig(), lens=model)
            assert det.found, det.message
            expected = model.project(platform.marker_corners_base(pose)[index])
            err = min(np.linalg.norm(np.roll(det.corners, k, axis=0)[::s] - expected,
                                     axis=1).max() for k in range(4) for s in (1, -1))
            assert err < 0.15
        cams.close()


def test_uninvertible_distortion_is_refused():
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        lens = replace(sim.camera_model('camera_a'), d=[-1.2, 0.0, 0, 0, 0])
        with pytest.raises(ValueError, match='cannot be inverted'):
            ideal_rays(lens)


def test_undistort_pixels_inverts_distort_pixels():
    platform = load_platform()
    with PlatformSimulation(platform, W, H) as sim:
        lens = replace(sim.camera_model('camera_a'), d=WEBCAM_DISTORTION)
    px = np.array([[0.0, 0.0], [639.0, 479.0], [320.0, 100.0]])
    back = lens.distort_pixels(lens.undistort_pixels(px))
    assert np.abs(back - px).max() < 1e-6
    assert cv2.__version__
