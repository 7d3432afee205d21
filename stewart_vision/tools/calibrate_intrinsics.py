"""calibrate_intrinsics: camera matrix and plumb_bob distortion from chessboard/ChArUco images.

Input: a folder of .png/.jpg frames, a video file, or (with ROS 2) ``--topic`` to grab frames
from a sensor_msgs/Image topic. Output: a camera_calibration_parsers YAML (the format of the
ROS camera_calibration package), loaded by the camera node and the pose estimator.

Exit codes: 0 written; 1 calibration not possible with this input (the message says why);
2 usage error (missing input, bad option).
"""

from __future__ import annotations

import argparse
import os
import sys

PROG = 'calibrate_intrinsics'


def frames_from_topic(topic: str, count: int, period_s: float = 0.5, timeout_s: float = 120.0):
    """Grab up to ``count`` frames (name, RGB image) from a ROS 2 image topic, one every
    period_s seconds (rclpy is imported only here)."""
    import time

    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from stewart_vision.ros.conversions import msg_to_image

    rclpy.init()
    frames, last = [], [0.0]
    node = Node('calibration_grabber')

    def on_image(msg):
        now = time.monotonic()
        if now - last[0] >= period_s and len(frames) < count:
            last[0] = now
            frames.append((f'frame_{len(frames):04d}', msg_to_image(msg).copy()))
            print(f'{PROG}: grabbed frame {len(frames)}/{count}', file=sys.stderr)

    node.create_subscription(Image, topic, on_image, 5)
    start = time.monotonic()
    try:
        while len(frames) < count and time.monotonic() - start < timeout_s:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return frames


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Calibrate a camera (K, plumb_bob distortion) from images of '
        'a chessboard or ChArUco board; writes a camera_calibration_parsers YAML.')
    p.add_argument('input', nargs='?', help='folder of .png/.jpg frames or a video file')
    p.add_argument('-o', '--output', required=True, help='YAML file to write')
    p.add_argument('--camera-name', default='camera', help='camera_name in the YAML')
    p.add_argument('--board', choices=('chessboard', 'charuco'), default='chessboard')
    p.add_argument('--cols', type=int, default=9,
                   help='chessboard inner corners along a row (charuco: squares along x)')
    p.add_argument('--rows', type=int, default=6,
                   help='chessboard inner corners along a column (charuco: squares along y)')
    p.add_argument('--square-mm', type=float, default=25.0, help='square side in mm')
    p.add_argument('--marker-mm', type=float, default=None,
                   help='charuco: ArUco marker side in mm (default 0.7 x square)')
    p.add_argument('--dictionary', default='DICT_4X4_50', help='charuco: ArUco dictionary')
    p.add_argument('--step', type=int, default=1, help='use every step-th frame of the input')
    p.add_argument('--max-views', type=int, default=40, help='views to calibrate with at most')
    p.add_argument('--min-move-px', type=float, default=None,
                   help='skip views whose corners moved less than this (default 2 %% of the '
                   'image diagonal)')
    p.add_argument('--min-views', type=int, default=8)
    p.add_argument('--min-coverage', type=float, default=0.5,
                   help='fraction of the image that the corners must cover (8 x 6 cells)')
    p.add_argument('--k3', action='store_true', help='also fit k3 (wide-angle lenses)')
    p.add_argument('--no-tangential', action='store_true', help='keep p1 = p2 = 0')
    p.add_argument('--topic', help='grab frames from this ROS 2 image topic instead')
    p.add_argument('--count', type=int, default=60, help='--topic: frames to grab')
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from stewart_vision.calibration import CalibrationError, iter_frames
    from stewart_vision.calibration.board_scene import ChessboardSpec
    from stewart_vision.calibration.intrinsics import CharucoSpec, calibrate_images
    from stewart_vision.camera.model import save_camera_info

    def fail(code, message):
        print(f'{PROG}: error: {message}', file=sys.stderr)
        return code

    if args.topic is None and args.input is None:
        return fail(2, 'give an input folder or video file (or --topic)')
    if args.input is not None and not os.path.exists(args.input):
        return fail(2, f'input {args.input!r} does not exist')
    out_dir = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(out_dir):
        return fail(2, f'output folder {out_dir!r} does not exist')
    try:
        if args.board == 'chessboard':
            board = ChessboardSpec(args.cols, args.rows, args.square_mm / 1000.0)
        else:
            marker = args.marker_mm if args.marker_mm else 0.7 * args.square_mm
            board = CharucoSpec(args.cols, args.rows, args.square_mm / 1000.0, marker / 1000.0,
                                args.dictionary)
            board.board()
    except (ValueError, CalibrationError) as exc:
        return fail(2, str(exc))
    try:
        if args.topic:
            frames = frames_from_topic(args.topic, args.count)
        else:
            frames = iter_frames(args.input, args.step)
        result = calibrate_images(
            frames, board, args.camera_name, max_views=args.max_views,
            min_move_px=args.min_move_px, fix_k3=not args.k3,
            fix_tangential=args.no_tangential, min_views=args.min_views,
            min_coverage=args.min_coverage)
    except CalibrationError as exc:
        return fail(1, str(exc))
    except ImportError as exc:
        return fail(2, f'--topic needs ROS 2 (rclpy): {exc}')
    print(result.summary())
    for name, error in sorted(result.per_view_rms_px.items()):
        print(f'  view {name}: {error:.3f} px')
    if result.skipped:
        print(f'  skipped {len(result.skipped)} frames: ' + ', '.join(
            f'{n} ({why})' for n, why in result.skipped[:10])
            + (' ...' if len(result.skipped) > 10 else ''))
    try:
        save_camera_info(result.camera, args.output)
    except OSError as exc:
        return fail(2, f'cannot write {args.output!r}: {exc.strerror}')
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
