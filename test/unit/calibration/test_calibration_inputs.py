"""The intrinsic calibration's other inputs: a ChArUco board (frames from a ROS 2 topic:
test/ros/test_calibration_topic.py)."""


import cv2
import numpy as np

from stewart_vision.calibration.board_scene import sample_board_poses
from stewart_vision.calibration.intrinsics import CharucoSpec, ChessboardSpec, calibrate_images
from stewart_vision.camera.model import CameraModel, intrinsics_from_fovy

W, H = 640, 480
TRUTH = CameraModel('camera', W, H, intrinsics_from_fovy(W, H, np.radians(51.25)))
CHARUCO = CharucoSpec(7, 5, 0.03, 0.022, 'DICT_4X4_50')
PX_PER_M = 4000.0            # resolution of the flat board image that is warped into view


def charuco_views(n, seed):
    """Exact pinhole views of a planar ChArUco board: the board image warped by the
    homography K [r1 r2 t] of each pose (closed form for a plane)."""
    board = CHARUCO.board()
    size = (int(CHARUCO.squares_x * CHARUCO.square_m * PX_PER_M),
            int(CHARUCO.squares_y * CHARUCO.square_m * PX_PER_M))
    flat = board.generateImage(size, marginSize=0)
    # The layout ChessboardSpec-like sampler needs: treat the board's squares as corners.
    spec = ChessboardSpec(CHARUCO.squares_x - 1, CHARUCO.squares_y - 1, CHARUCO.square_m)
    poses = sample_board_poses(spec, TRUTH, n, np.random.default_rng(seed),
                               distance_m=(0.35, 0.6), max_tilt_rad=0.6)
    frames = []
    for i, pose in enumerate(poses):
        r, t = pose.rotation, pose.position
        # Board pixel (u, v) -> board metres (origin at the first inner corner, as the
        # sampler places it), then into the camera.
        to_m = np.array([[1 / PX_PER_M, 0, -CHARUCO.square_m],
                         [0, 1 / PX_PER_M, -CHARUCO.square_m], [0, 0, 1]])
        hom = TRUTH.k @ np.column_stack([r[:, 0], r[:, 1], t]) @ to_m
        # Render 4x larger and average 4x4 blocks (pixel-area integration): output pixel u
        # covers high-resolution pixels 4u .. 4u+3, centred at 4u + 1.5.
        s = np.array([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]])
        big = cv2.warpPerspective(flat, s @ hom, (4 * W, 4 * H), flags=cv2.INTER_LINEAR,
                                  borderValue=255)
        img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
        frames.append((f'view_{i:02d}', cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)))
    return frames


def test_charuco_board_gives_the_intrinsics():
    result = calibrate_images(charuco_views(18, 3), CHARUCO, 'camera')
    k = result.camera.k
    assert abs(k[0, 0] / TRUTH.k[0, 0] - 1) < 0.005 and abs(k[1, 1] / TRUTH.k[1, 1] - 1) < 0.005
    assert abs(k[0, 2] - TRUTH.k[0, 2]) < 2.0 and abs(k[1, 2] - TRUTH.k[1, 2]) < 2.0
    assert result.rms_px < 0.5


def test_charuco_markers_larger_than_squares_is_a_clear_error(tmp_path, capsys):
    from stewart_vision.tools import calibrate_intrinsics
    cv2.imwrite(str(tmp_path / 'view.png'), np.full((48, 64, 3), 200, np.uint8))
    code = calibrate_intrinsics.main([str(tmp_path), '-o', str(tmp_path / 'c.yaml'),
                                      '--board', 'charuco', '--square-mm', '25',
                                      '--marker-mm', '30'])
    err = capsys.readouterr().err
    assert code in (1, 2) and 'smaller than its squares' in err and 'Traceback' not in err
