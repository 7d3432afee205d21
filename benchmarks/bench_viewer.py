"""Does the view slow the loop? End-to-end latency (last image published -> leg lengths
received, wall time) without the viewer, with the viewer and no client, and with the viewer
and a Foxglove WebSocket client subscribed to every channel (scene, images, series).

Frame sets are rendered once by the MuJoCo scene (bench_latency.render_frames) and replayed at
--rate Hz to the real detector, estimator and IK nodes, each on its own executor thread as in
the pipeline, the frames handed over in-process as the pipeline's cameras hand them (so the
viewer's image subscription, too, gets them without a message being built); the viewer runs
on its own thread too, as ``pipeline --foxglove`` runs it. The client is a ``websockets``
client on 127.0.0.1 in a process of its own, as Foxglove's app is. In the client's runs it
watches every channel for ``--block`` sets and nothing for the next block, in turn; the table
shows the two apart, so the client's cost is measured within one run, where slow drift of the
machine affects both alike (between runs, one mode's median moves by 1-2 ms on this machine).
DDS stays on loopback.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from benchmarks.common import add_results_args, run  # noqa: E402
from benchmarks.graph_runner import FoxgloveClient as Client  # noqa: E402

MODES = ('without viewer', 'viewer, no client', 'viewer + Foxglove client (all channels)')
IDLE = '... the same runs, the client watching nothing'


def run_mode(mode: str, sets, cameras, names, args) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from stewart_vision.ros import intra_process, topics
    from stewart_vision.ros.conversions import (camera_info_msg, ns_to_stamp, pose_to_msg,
                                                stamp_to_ns)
    from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
    from stewart_vision.ros.spinning import NodeThreads
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode

    ctx = Context()
    rclpy.init(context=ctx)
    nodes = [MarkerDetectorNode(context=ctx), PoseEstimatorNode(context=ctx),
             InverseKinematicsNode(context=ctx)]
    viewer = None
    if mode != MODES[0]:
        from stewart_vision.ros.viewer import ViewerNode
        viewer = ViewerNode(context=ctx, parameter_overrides=[
            Parameter('foxglove_port', value=0)])
        nodes.append(viewer)
    pub = rclpy.create_node('frame_player', namespace='/stewart', context=ctx)
    # The frames go in-process, as the pipeline's cameras hand them to the detector.
    img_pubs = {c: topics.publisher(pub, topics.FRAME, f'{c}/image_raw', SENSOR_QOS)
                for c in names}
    info_pubs = {c: topics.publisher(pub, topics.CAMERA_INFO, f'{c}/camera_info', SENSOR_QOS)
                 for c in names}   # as the cameras do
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
    spin = NodeThreads([*nodes, pub], ctx)
    client = None
    if mode == MODES[2]:
        client = Client(viewer.foxglove_port)
        client.start()
        time.sleep(0.5)            # the viewer subscribes the images it now has to show
    published, watching, settled = {}, {}, 0
    try:
        warmup = 5
        for i in range(args.frames + warmup):
            if client is not None and i >= warmup and (i - warmup) % args.block == 0:
                # Blocks of sets with the client watching everything and watching nothing,
                # in turn: the two are compared within one run, drift alike.
                client.watch.set() if (i - warmup) // args.block % 2 == 0 else \
                    client.watch.clear()
                settled = i + round(args.settle * args.rate)
            frame_set = sets[i % len(sets)]
            stamp_ns = pub.get_clock().now().nanoseconds
            header = Header(stamp=ns_to_stamp(stamp_ns))
            for c in names:     # a header each: a published object is never changed
                info_pubs[c].publish(camera_info_msg(cameras[c], Header(
                    stamp=header.stamp, frame_id=f'{c}_optical_frame')))
            msgs = {c: topics.Frame(
                Header(stamp=header.stamp, frame_id=f'{c}_optical_frame'),
                intra_process.readonly(frame_set[c])) for c in names}
            if i >= warmup and i >= settled:
                published[stamp_ns] = time.perf_counter()
                watching[stamp_ns] = client is not None and client.watch.is_set()
            for c in names:
                img_pubs[c].publish(msgs[c])
            time.sleep(1.0 / args.rate)
        time.sleep(1.0)
    finally:
        if client is not None:
            client.stop()
        spin.stop()
        rclpy.try_shutdown(context=ctx)
    e2e = [legs[s] - t for s, t in published.items() if s in legs]
    idle = [legs[s] - t for s, t in published.items() if s in legs and not watching[s]]
    if client is not None:     # the watching blocks; the others are the next row
        e2e = [legs[s] - t for s, t in published.items() if s in legs and watching[s]]
    return {'e2e_ms': np.array(e2e) * 1e3, 'complete': len(e2e),
            'published': sum(watching.values()) if client is not None else len(published),
            'idle_ms': np.array(idle) * 1e3 if client is not None else None,
            'idle_published': len(published) - sum(watching.values()),
            'scenes': viewer.scenes_sent if viewer else 0,
            'images': viewer.images_sent if viewer else 0,
            'client_msgs': client.received if client else 0,
            'client_error': client.error if client else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--frames', type=int, default=100, help='frame sets per mode')
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=960)
    parser.add_argument('--rate', type=float, default=10.0, help='frame sets per second')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--abba', action='store_true',
                        help='run the modes forward then backward (each twice, --frames '
                             'each time) and pool them, so drift over the run, such as a '
                             'later mode running in an older process, affects every mode alike')
    parser.add_argument('--rounds', type=int, default=1,
                        help='run the order (forward, or forward and backward) this many '
                             'times; the table shows each run\'s median, so the spread of one '
                             'mode between its runs is there to compare the modes against')
    parser.add_argument('--block', type=int, default=20,
                        help='with the client: sets per block; the client watches every '
                             'channel in one block and nothing in the next')
    parser.add_argument('--settle', type=float, default=0.5,
                        help='seconds left out at the start of each block (the viewer '
                             'subscribes and unsubscribes the images within 0.25 s)')
    add_results_args(parser)
    args = parser.parse_args(argv)
    if args.block <= round(args.settle * args.rate):
        parser.error(f'--block {args.block} leaves no set after --settle {args.settle:g} s at '
                     f'{args.rate:g} Hz ({round(args.settle * args.rate)} sets)')
    from benchmarks.bench_latency import render_frames
    platform, cameras, sets = render_frames(min(args.frames, 20), args.width, args.height,
                                            args.seed)
    names = platform.cameras.names
    order = (list(MODES) + (list(MODES[::-1]) if args.abba else [])) * max(1, args.rounds)
    results, run_medians = {}, {m: [] for m in (*MODES, IDLE)}
    for mode in order:
        r = run_mode(mode, sets, cameras, names, args)
        run_medians[mode].append(np.median(r['e2e_ms']) if r['e2e_ms'].size else np.nan)
        if r['idle_ms'] is not None:
            run_medians[IDLE].append(np.median(r['idle_ms']) if r['idle_ms'].size else np.nan)
        if mode in results:
            a = results[mode]
            r = {k: (None if a[k] is None else np.concatenate([a[k], r[k]]))
                 if k.endswith('_ms') else a[k] or r[k] if k == 'client_error' else a[k] + r[k]
                 for k in r}
        results[mode] = r
    rows = []
    for mode, r in results.items():
        rows.append((mode, r['e2e_ms'], r['complete'], r['published'], r))
        if r['idle_ms'] is not None:
            rows.append((IDLE, r['idle_ms'], r['idle_ms'].size, r['idle_published'], None))
    from benchmarks.common import cpu_model
    print(f'\nEnd-to-end latency with and without the viewer, {args.width}x{args.height} '
          f'frames, {args.rate:g} sets/s, {args.frames} sets per run, '
          f'{order.count(MODES[0])} run(s) per mode'
          f'{" (modes run forward, then backward)" if args.abba else ""}; with the client, '
          f'blocks of {args.block} sets watching and watching nothing in turn, the first '
          f'{args.settle:g} s of each block left out; {cpu_model()}, {os.cpu_count()} cores\n')
    print('| mode | sets reaching leg_lengths | median ms | median of each run ms | p99 ms '
          '| scenes sent | images sent | client messages |\n|---|---|---|---|---|---|---|---|')
    ok = True
    for mode, a, complete, published, r in rows:
        med, p99 = (np.median(a), np.percentile(a, 99)) if a.size else (np.nan, np.nan)
        runs = ' / '.join(f'{m:.2f}' for m in run_medians[mode])
        counts = ('| | |' if r is None else
                  f'| {r["scenes"]} | {r["images"]} | {r["client_msgs"]} |')
        print(f'| {mode} | {complete}/{published} | {med:.2f} | {runs} | {p99:.2f} {counts}')
        ok &= complete > 0          # a broken graph fails; the rate is the table's
        if r is not None and r['client_error']:
            print(f'\nclient error: {r["client_error"]}')
            ok = False
    return 0 if ok else 1


if __name__ == '__main__':
    code = run('bench_viewer', main)
    # As in bench_faults: leave without racing the server's and DDS's threads at teardown.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
