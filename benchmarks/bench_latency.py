#!/usr/bin/env python3
"""Latency from a frame set's publish to the leg-length publish, per stage (wall time).

Frames are rendered once by the MuJoCo scene (or replayed from --frames DIR saved by
bench_accuracy.py --save-frames), then published at --rate Hz to the real detector, estimator
and IK nodes, each on its own executor thread as in the pipeline. Stage times come from
wrapping the nodes' callbacks with timers. DDS stays on loopback, in its own domain.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import threading
import time

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402


def render_frames(n, width, height, seed):
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.sim.simulation import PlatformSimulation
    platform = load_platform()
    rng = np.random.default_rng(seed)
    sets = []
    with PlatformSimulation(platform, width, height) as sim:
        cameras = sim.cameras()
        for pose in platform.envelope.sample(rng, platform.home_pose, n):
            sim.set_pose(pose)
            sets.append({c: sim.render(c) for c in platform.cameras.names})
    return platform, cameras, sets


def load_frames(folder):
    """Frame sets saved by ``bench_accuracy.py --save-frames DIR``: meta.npz holds the cameras,
    every other .npz one frame set (an image per camera)."""
    from stewart_vision.camera.model import CameraModel
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.geometry.pose import Pose
    platform = load_platform()
    names = platform.cameras.names
    meta_path = os.path.join(folder, 'meta.npz')
    files = sorted(f for f in glob.glob(os.path.join(folder, '*.npz')) if f != meta_path)
    if not os.path.exists(meta_path) or not files:
        raise SystemExit(f'{folder} holds no frames saved by bench_accuracy.py --save-frames')
    meta = np.load(meta_path)
    w, h = int(meta['width']), int(meta['height'])
    cameras = {n: CameraModel(n, w, h, meta[f'{n}_k'], None,
                              Pose(meta[f'{n}_position'], meta[f'{n}_quaternion']))
               for n in names}
    sets = []
    for f in files:
        d = np.load(f)
        sets.append({n: d[n] for n in names})
    return platform, cameras, sets


def timed(obj, name, log, key_fn):
    original = getattr(obj, name)

    def wrapper(*args):
        t0 = time.perf_counter()
        try:
            return original(*args)
        finally:
            log.append((key_fn(*args), t0, time.perf_counter()))
    setattr(obj, name, wrapper)


def stats(values_ms):
    a = np.asarray(values_ms)
    return (float(np.median(a)), float(np.percentile(a, 99))) if a.size else (np.nan, np.nan)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--frames', type=int, default=100, help='frame sets to publish')
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=960)
    parser.add_argument('--rate', type=float, default=10.0, help='frame sets per second')
    parser.add_argument('--frames-dir', default='',
                        help='replay frame sets saved by bench_accuracy.py --save-frames')
    parser.add_argument('--seed', type=int, default=7)
    args = parser.parse_args(argv)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image, JointState
    from std_msgs.msg import Header
    from stewart_vision.ros.conversions import (camera_info_msg, image_to_msg, ns_to_stamp,
                                                pose_to_msg, stamp_to_ns)
    from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode

    if args.frames_dir:
        platform, cameras, sets = load_frames(args.frames_dir)
    else:
        platform, cameras, sets = render_frames(min(args.frames, 20), args.width, args.height,
                                                args.seed)
    names = platform.cameras.names
    rclpy.init()
    detector, estimator, ik = MarkerDetectorNode(), PoseEstimatorNode(), InverseKinematicsNode()
    log = {'detect': [], 'fuse': [], 'ik': []}
    timed(detector, '_on_image', log['detect'], lambda c, m: (stamp_to_ns(m.header.stamp), c))
    timed(estimator, '_fuse', log['fuse'], lambda fs, stamp: stamp_to_ns(stamp))
    timed(ik, '_on_pose', log['ik'], lambda m: stamp_to_ns(m.header.stamp))
    pub = rclpy.create_node('frame_player', namespace='/stewart')
    img_pubs = {c: pub.create_publisher(Image, f'{c}/image_raw', SENSOR_QOS) for c in names}
    info_pubs = {c: pub.create_publisher(CameraInfo, f'{c}/camera_info', SENSOR_QOS)
                 for c in names}
    pose_pubs = {c: pub.create_publisher(PoseStamped, f'{c}/camera_pose', LATCHED_QOS)
                 for c in names}
    legs = {}
    pub.create_subscription(JointState, 'leg_lengths',
                            lambda m: legs.__setitem__(stamp_to_ns(m.header.stamp),
                                                       time.perf_counter()), RESULT_QOS)
    for c in names:
        msg = PoseStamped()
        msg.header.frame_id = 'base_link'
        msg.pose = pose_to_msg(cameras[c].pose)
        pose_pubs[c].publish(msg)
    executors, threads = [], []
    for node in (detector, estimator, ik, pub):
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        executors.append(ex)
        threads.append(threading.Thread(target=ex.spin, daemon=True))
        threads[-1].start()
    published = {}
    try:
        # Warm-up: discovery and the first (cold-start) estimate are not measured.
        warmup = 5
        for i in range(args.frames + warmup):
            frame_set = sets[i % len(sets)]
            stamp_ns = pub.get_clock().now().nanoseconds   # the nodes run on wall time
            header = Header(stamp=ns_to_stamp(stamp_ns))
            for c in names:
                header.frame_id = f'{c}_optical_frame'
                info_pubs[c].publish(camera_info_msg(cameras[c], header))
            msgs = {c: image_to_msg(frame_set[c],
                                    Header(stamp=header.stamp, frame_id=f'{c}_optical_frame'))
                    for c in names}
            for c in names:
                img_pubs[c].publish(msgs[c])
            if i >= warmup:
                published[stamp_ns] = time.perf_counter()
            time.sleep(1.0 / args.rate)
        time.sleep(1.0)
    finally:
        for ex in executors:
            ex.shutdown(timeout_sec=2.0)
        rclpy.try_shutdown()

    detect = {}
    for (stamp, cam), t0, t1 in log['detect']:
        detect.setdefault(stamp, []).append((t0, t1))
    fuse = {s: (t0, t1) for s, t0, t1 in log['fuse']}
    ikt = {s: (t0, t1) for s, t0, t1 in log['ik']}
    rows = {k: [] for k in ('transport (images)', 'detection (3 images)',
                            'transport + sync (markers)', 'estimation', 'transport (pose)',
                            'inverse kinematics', 'end to end')}
    complete = 0
    for stamp, t_pub in published.items():
        if stamp not in legs or stamp not in fuse or stamp not in ikt or \
                len(detect.get(stamp, [])) < 3:
            continue
        complete += 1
        d = sorted(detect[stamp])
        rows['transport (images)'].append((d[-1][0] - t_pub))
        rows['detection (3 images)'].append(sum(t1 - t0 for t0, t1 in d))
        rows['transport + sync (markers)'].append(fuse[stamp][0] - d[-1][1])
        rows['estimation'].append(fuse[stamp][1] - fuse[stamp][0])
        rows['transport (pose)'].append(ikt[stamp][0] - fuse[stamp][1])
        rows['inverse kinematics'].append(ikt[stamp][1] - ikt[stamp][0])
        rows['end to end'].append(ikt[stamp][1] - t_pub)
    from machine_info import cpu_model
    cpu = cpu_model()
    print(f'\nLatency, {sets[0][names[0]].shape[1]}x{sets[0][names[0]].shape[0]} frames, '
          f'{args.rate:g} sets/s, {complete}/{len(published)} sets reached leg_lengths; '
          f'{cpu}, {os.cpu_count()} cores\n')
    print('| stage | median ms | p99 ms |\n|---|---|---|')
    for name, values in rows.items():
        med, p99 = stats(np.array(values) * 1e3)
        print(f'| {name} | {med:.2f} | {p99:.2f} |')
    return 0 if complete >= 0.8 * len(published) else 1


if __name__ == '__main__':
    raise SystemExit(main())
