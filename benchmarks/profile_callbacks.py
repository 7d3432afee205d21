"""Where the pipeline's time goes: the detector, estimator and IK callbacks called directly
(no executor, no DDS) on rendered frames, plus what DDS would add per image (serialising and
deserialising a sensor_msgs/Image), then a cProfile listing of the callbacks.

The same frame set is replayed with a fresh stamp each time (tracking finds the marker where
it was, as at 30 Hz on a moving platform).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from benchmarks.common import add_results_args, run  # noqa: E402


class _Sink:
    """A publisher stand-in that keeps what is published."""

    def __init__(self, out, key=None):
        self.out, self.key = out, key

    def publish(self, item, msg=None):
        self.out.append((self.key, item))

    def get_subscription_count(self):
        return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=960)
    parser.add_argument('--frames', type=int, default=60, help='frame sets to run')
    parser.add_argument('--top', type=int, default=25, help='cProfile rows to print')
    add_results_args(parser)
    args = parser.parse_args(argv)

    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header
    from benchmarks.graph_runner import render_frames
    from benchmarks.common import machine_line
    from stewart_vision.ros.conversions import camera_info_msg, image_to_msg, ns_to_stamp
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.ros.topics import frame_from_msg

    platform, cameras, sets = render_frames(1, args.width, args.height, 7)
    names = platform.cameras.names
    rclpy.init()
    det, est, ik = MarkerDetectorNode(), PoseEstimatorNode(), InverseKinematicsNode()
    for c in names:
        est._on_info(c, camera_info_msg(cameras[c], Header()))     # checked, as it arrives
        est.poses[c] = cameras[c].pose
    markers, poses, legs = [], [], []
    det.marker_pub = {c: _Sink(markers, c) for c in names}
    est.pose_pub = _Sink(poses)
    ik.legs_pub = _Sink(legs)
    msgs = {c: image_to_msg(sets[0][c], Header(frame_id=f'{c}_optical_frame')) for c in names}

    def one_set():
        stamp = ns_to_stamp(est.get_clock().now().nanoseconds)
        t = [time.perf_counter()]
        wire = {}
        for c in names:
            msgs[c].header.stamp = stamp
            wire[c] = serialize_message(msgs[c])
        t.append(time.perf_counter())
        images = {c: deserialize_message(wire[c], Image) for c in names}
        t.append(time.perf_counter())
        markers.clear()
        for c in names:
            det._on_image(c, frame_from_msg(images[c]))     # the subscription's conversion
        t.append(time.perf_counter())
        poses.clear()
        for c, m in markers:
            est._on_marker(c, m)
        t.append(time.perf_counter())
        for _, p in poses:
            ik._on_pose(p)
        t.append(time.perf_counter())
        return np.diff(t) * 1e3

    try:
        for _ in range(5):
            one_set()
        times = np.array([one_set() for _ in range(args.frames)])
        profile = cProfile.Profile()
        profile.enable()
        for _ in range(args.frames):
            one_set()
        profile.disable()
    finally:
        rclpy.try_shutdown()
    print(f'\nCallbacks called directly, {args.width}x{args.height}, {args.frames} sets, '
          f'{len(legs)} leg sets published; {machine_line()}\n')
    print('| step | median ms | p99 ms |\n|---|---|---|')
    for name, col in zip(('serialise 3 images (DDS publisher side)',
                          'deserialise 3 images (DDS subscriber side)',
                          'detector callback x 3 (conversion, detection, publishing)',
                          'estimator callbacks (sync, estimate, publishing)',
                          'IK callback (IK, publishing)'), times.T):
        print(f'| {name} | {np.median(col):.3f} | {np.percentile(col, 99):.3f} |')
    print()
    pstats.Stats(profile).sort_stats('cumulative').print_stats(args.top)
    if not legs:        # the estimator fused nothing: its rows time a set that fails early
        print('MISSED: no leg lengths were published', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(run('profile_callbacks', main))
