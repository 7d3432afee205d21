"""Faults, transport and soak: how the graph answers bad input, how many frames survive the
trip between processes, and whether a long pipeline run stays flat.

1. Faults (the real nodes in this process, fed by a probe over DDS): for each fault, the time
   from its start to the first /diagnostics status at the expected level, what was published
   that should not have been while it lasted (must be 0), and the time from its end to the
   status being OK again.
2. Delivery between two processes (stewart_vision.ros.transport): rgb8 frames at 30 Hz, with
   the stock Fast DDS settings and with the shipped profile.
3. Soak: ``pipeline`` as a subprocess for --soak-s: its RSS at start and end, leg lengths
   published against frame sets rendered, the longest gap between two leg lengths.

Full size: ``--soak-s 600`` (10 min), delivery at 320x240, 640x480 and 1280x960. CI (what
dev/test.sh runs): ``--soak-s 20 --sizes 320x240,640x480 --frames 10``, which checks that the
paths run, not the memory trend. DDS stays on loopback, in its own domain.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
from benchmarks.common import ROOT, add_results_args, run  # noqa: E402

import numpy as np  # noqa: E402

OK, WARN, ERROR = 0, 1, 2
W, H = 160, 120


# --- 1. faults ----------------------------------------------------------------------------------
class Graph:
    """Nodes on executor threads plus a probe node that feeds and listens."""

    def __init__(self, ctx, nodes, cameras=('camera_a',)):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped, PoseStamped
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
        from stewart_vision.ros.spinning import NodeThreads
        self.probe = probe = Node('bench_fault_probe', context=ctx)
        self.image_pub = {c: probe.create_publisher(Image, f'/stewart/{c}/image_raw',
                                                    SENSOR_QOS) for c in cameras}
        self.info_pub = {c: probe.create_publisher(CameraInfo, f'/stewart/{c}/camera_info',
                                                   SENSOR_QOS) for c in cameras}
        self.pose_pub = probe.create_publisher(PoseStamped, '/stewart/pose', RESULT_QOS)
        self.markers = {c: [] for c in cameras}          # (t, n corners, stamp ns)
        for c in cameras:
            probe.create_subscription(PolygonStamped, f'/stewart/{c}/marker',
                                      lambda m, c=c: self.markers[c].append(
                                          (time.monotonic(), len(m.polygon.points),
                                           _ns(m.header.stamp))), RESULT_QOS)
        self.legs = []
        probe.create_subscription(JointState, '/stewart/leg_lengths',
                                  lambda m: self.legs.append(time.monotonic()), RESULT_QOS)
        self.diag = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(
            (time.monotonic(), s.name, s.level[0], s.message) for s in m.status), 50)
        self.spin = NodeThreads(list(nodes) + [probe], ctx)

    def first(self, name: str, level: int, since: float, timeout_s: float = 5.0):
        """Seconds from ``since`` to the first status of ``name`` at ``level`` (nan if none
        came within timeout_s)."""
        end = time.monotonic() + timeout_s
        while True:
            for t, n, lvl, _ in list(self.diag):
                if t >= since and name in n and lvl == level:
                    return t - since
            if time.monotonic() > end:
                return math.nan
            time.sleep(0.01)

    def close(self):
        self.spin.stop()


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Feeder:
    """Frames and camera_info for each camera at 20 Hz from a thread; fields can change."""

    def __init__(self, graph, cams):
        from std_msgs.msg import Header
        from stewart_vision.camera.rig import nominal_cameras
        from stewart_vision.geometry.platform import load_platform
        from stewart_vision.ros.conversions import camera_info_msg
        self.g, self.on, self.n = graph, {c: True for c in cams}, 0
        self.cams = nominal_cameras(load_platform(), W, H)
        self.info = {c: camera_info_msg(self.cams[c], Header()) for c in cams}
        self.image = {c: marker_image() for c in cams}
        self.encoding = {c: 'rgb8' for c in cams}
        self.stamps = []                                   # (stamp ns, encoding of camera_a)
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        from std_msgs.msg import Header
        from stewart_vision.ros.conversions import image_to_msg, ns_to_stamp
        while not self.stop:
            self.n += 1
            header = Header(stamp=ns_to_stamp(self.n * 50_000_000), frame_id='optical')
            for c, on in self.on.items():
                if on:
                    msg = image_to_msg(self.image[c], header)
                    msg.encoding = self.encoding[c]
                    self.info[c].header = header
                    self.g.image_pub[c].publish(msg)
                    self.g.info_pub[c].publish(self.info[c])
            self.stamps.append((self.n * 50_000_000, self.encoding.get('camera_a')))
            time.sleep(0.05)

    def close(self):
        self.stop = True
        self.thread.join(timeout=2.0)


def marker_image():
    from stewart_vision.detection.synthetic import render_marker
    return render_marker(W, H, [[58, 42], [103, 38], [107, 83], [62, 87]])


def wait(pred, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not pred():
        time.sleep(0.01)
    return pred()


def detector_faults(ctx, fault_s: float) -> list[tuple]:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Header
    from stewart_vision.ros.conversions import camera_info_msg
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    rows = []
    node = MarkerDetectorNode(context=ctx, parameter_overrides=[
        Parameter('cameras', value=['camera_a', 'camera_b'])])
    g = Graph(ctx, [node], cameras=('camera_a', 'camera_b'))
    feed = Feeder(g, ['camera_a', 'camera_b'])
    try:
        both = ('camera_a', 'camera_b')
        wait(lambda: not any(math.isnan(g.first(c, OK, 0, 0)) for c in both), 20.0)

        # camera_b stops: ERROR "no images"; lying "found" statuses while it is dead.
        feed.on['camera_b'] = False
        t0 = time.monotonic()
        detected = g.first('camera_b', ERROR, t0)
        time.sleep(fault_s)
        lies = sum(1 for t, n, lvl, msg in g.diag if t > t0 + 1.0 and 'camera_b' in n and
                   (lvl != ERROR or msg == 'found'))
        feed.on['camera_b'] = True
        t1 = time.monotonic()
        rows.append(('camera_b stops (detector)', detected, lies, g.first('camera_b', OK, t1)))

        # camera_info with k1 = 1e6: WARN "camera_info refused"; frames blinded (no marker).
        bad = camera_info_msg(feed.cams['camera_a'], Header())
        bad.d = [1e6, 0.0, 0.0, 0.0, 0.0]
        feed.info['camera_a'] = bad
        t0 = time.monotonic()
        detected = g.first('camera_a', WARN, t0)
        time.sleep(fault_s)
        blinded = sum(1 for t, n, _ in g.markers['camera_a'] if t > t0 + 0.2 and n != 4)
        feed.info['camera_a'] = camera_info_msg(feed.cams['camera_a'], Header())
        t1 = time.monotonic()
        rows.append(('camera_info k1 = 1e6 (detector)', detected, blinded,
                     g.first('camera_a', OK, t1)))

        # Bad images (16UC1): ERROR while recent; a marker published for a bad image.
        feed.encoding['camera_a'] = '16UC1'
        t0 = time.monotonic()
        detected = g.first('camera_a', ERROR, t0)
        time.sleep(fault_s)
        bad_stamps = {s for s, e in feed.stamps if e == '16UC1'}
        feed.encoding['camera_a'] = 'rgb8'
        t1 = time.monotonic()
        invalid = sum(1 for _, n, s in g.markers['camera_a'] if s in bad_stamps and n)
        rows.append(('bad image encoding (detector)', detected, invalid,
                     g.first('camera_a', OK, t1)))

        # A parameter the core cannot use: refused; detector alive, config unchanged.
        client = AsyncParameterClient(g.probe, '/stewart/marker_detector')
        client.wait_for_services(timeout_sec=10.0)
        before = node.config
        t0 = time.monotonic()
        fut = client.set_parameters([Parameter('detector.colour_weights', value=[1.0])])
        wait(fut.done, 5.0)
        detected = time.monotonic() - t0 if fut.done() and not \
            fut.result().results[0].successful else math.nan
        applied = int(node.config is not before)
        t1 = time.monotonic()
        alive = wait(lambda: any(t > t1 and n == 4 for t, n, _ in g.markers['camera_a']), 5.0)
        rows.append(('colour_weights = [1.0] (detector)', detected, applied,
                     time.monotonic() - t1 if alive else math.nan))
    finally:
        feed.close()
        g.close()
    return rows


def ik_faults(ctx, fault_s: float) -> list[tuple]:
    from geometry_msgs.msg import PoseStamped
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.geometry.pose import Pose
    from stewart_vision.ros.conversions import ns_to_stamp, pose_to_msg
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    platform = load_platform()
    node = InverseKinematicsNode(context=ctx)
    g = Graph(ctx, [node], cameras=())
    counter = [1]

    def pose(stamp=True, frame='base_link', scale=1.0):
        msg = PoseStamped()
        counter[0] += 1
        msg.header.stamp = ns_to_stamp(counter[0] * 50_000_000 if stamp else 0)
        msg.header.frame_id = frame
        msg.pose = pose_to_msg(Pose.from_rpy(0.0, 0.0, platform.home_height_m + 0.003,
                                             0.01, 0.0, 0.0))
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = o.x * scale, o.y * scale, o.z * scale, o.w * scale
        return msg

    def stream(make, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            g.pose_pub.publish(make())
            time.sleep(0.05)

    rows = []
    try:
        wait(lambda: g.pose_pub.get_subscription_count() > 0, 5.0)
        stream(pose, 1.0)
        for label, make in (('pose stamp 0 (IK)', lambda: pose(stamp=False)),
                            ('pose in camera_a_optical_frame (IK)',
                             lambda: pose(frame='camera_a_optical_frame')),
                            ('quaternion norm 1.001 (IK)', lambda: pose(scale=1.001))):
            n = len(g.legs)
            t0 = time.monotonic()
            th = threading.Thread(target=stream, args=(make, fault_s))
            th.start()
            detected = g.first('inverse_kinematics', ERROR, t0)
            th.join()
            published = len(g.legs) - n
            t1 = time.monotonic()
            th = threading.Thread(target=stream, args=(pose, 3.0))
            th.start()
            recovered = g.first('inverse_kinematics', OK, t1)
            th.join()
            rows.append((label, detected, published, recovered))
        # No poses at all: "no leg lengths published" ERROR.
        t0 = time.monotonic()
        detected = g.first('inverse_kinematics', ERROR, t0)
        t1 = time.monotonic()
        th = threading.Thread(target=stream, args=(pose, 2.0))
        th.start()
        rows.append(('no poses (IK)', detected, 0, g.first('inverse_kinematics', OK, t1)))
        th.join()
    finally:
        g.close()
    return rows


def fault_table(fault_s: float) -> str:
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        rows = detector_faults(ctx, fault_s) + ik_faults(ctx, fault_s)
    finally:
        rclpy.try_shutdown(context=ctx)
    out = ['| fault | detected in (s) | published while faulty (must be 0) | recovered in (s) |',
           '|---|---|---|---|']
    for label, det, pub, rec in rows:
        out.append(f'| {label} | {det:.2f} | {pub} | {rec:.2f} |')
    return '\n'.join(out)


# --- 2. delivery --------------------------------------------------------------------------------
def delivery_table(sizes, frames: int, rate_hz: float) -> str:
    from stewart_vision.ros.transport import delivery
    out = [f'| frame (rgb8) | stock Fast DDS: received of {frames} | shipped profile: '
           f'received of {frames} |', '|---|---|---|']
    for w, h in sizes:
        stock = delivery(w, h, frames, rate_hz, profile=False)
        shipped = delivery(w, h, frames, rate_hz, profile=True)
        out.append(f'| {w}x{h} at {rate_hz:g} Hz | {stock} ({100 * stock / frames:.0f} %) | '
                   f'{shipped} ({100 * shipped / frames:.0f} %) |')
    return '\n'.join(out)


# --- 3. soak ------------------------------------------------------------------------------------
def rss_mb(pid: int) -> float:
    """Resident set size of a process (MB), nan when it is gone."""
    try:
        with open(f'/proc/{pid}/status', encoding='utf-8') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return float(line.split()[1]) / 1024
    except OSError:
        pass
    return math.nan


def soak(seconds: float, width: int, height: int) -> str:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from stewart_vision.ros.qos import RESULT_QOS
    from stewart_vision.ros.spinning import NodeThreads
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node('bench_soak_listener', context=ctx)
    legs, frames = [], []
    node.create_subscription(JointState, '/stewart/leg_lengths',
                             lambda m: legs.append(time.monotonic()), RESULT_QOS)
    node.create_subscription(PoseStamped, '/stewart/ground_truth/pose',
                             lambda m: frames.append(time.monotonic()), RESULT_QOS)
    spin = NodeThreads([node], ctx)
    proc = subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.pipeline', '--quiet',
                             '--ros-args', '-p', f'width:={width}', '-p', f'height:={height}'],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        if not wait(lambda: legs or proc.poll() is not None, 120.0) or not legs:
            proc.send_signal(signal.SIGINT)
            raise RuntimeError('the pipeline published no leg lengths in 120 s (markers need '
                               '>= 320x240): ' + proc.communicate(timeout=60)[1][-800:])
        rss0, t0 = rss_mb(proc.pid), time.monotonic()
        n_legs0, n_frames0 = len(legs), len(frames)
        while time.monotonic() < t0 + seconds and proc.poll() is None:
            time.sleep(0.5)
        rss1, t1 = rss_mb(proc.pid), time.monotonic()
        window = [t for t in legs if t0 <= t <= t1]
        gaps = np.diff([t0] + window + [t1]) if window else np.array([t1 - t0])
        n_legs, n_frames = len(legs) - n_legs0, len(frames) - n_frames0
    finally:
        if proc.returncode is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
        spin.stop()
        rclpy.try_shutdown(context=ctx)
    return '\n'.join([
        '| soak | duration (s) | RSS start (MB) | RSS end (MB) | leg lengths / frame sets | '
        'longest gap (s) | exit code |', '|---|---|---|---|---|---|---|',
        f'| pipeline {width}x{height} | {t1 - t0:.0f} | {rss0:.0f} | {rss1:.0f} | {n_legs} / '
        f'{n_frames} | {gaps.max():.2f} | {proc.returncode} |'])


def main(argv=None) -> int:
    from benchmarks.common import machine_line
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--fault-s', type=float, default=2.0, help='how long each fault lasts')
    ap.add_argument('--sizes', default='320x240,640x480,1280x960',
                    help='delivery frame sizes, WxH comma-separated')
    ap.add_argument('--frames', type=int, default=50, help='frames per delivery run')
    ap.add_argument('--rate', type=float, default=30.0, help='delivery rate, Hz')
    ap.add_argument('--soak-s', type=float, default=600.0, help='soak duration; 0: no soak')
    ap.add_argument('--width', type=int, default=640, help='soak image width (>= 320)')
    ap.add_argument('--height', type=int, default=480, help='soak image height (>= 240)')
    add_results_args(ap)
    args = ap.parse_args(argv)
    sizes = [tuple(int(v) for v in s.split('x')) for s in args.sizes.split(',') if s]
    print(f'Machine: {machine_line()}\n')
    print(f'**Faults** (nodes in one process, {W}x{H} frames at 20 Hz, each fault '
          f'{args.fault_s:g} s)\n')
    print(fault_table(args.fault_s), flush=True)
    print(f'\n**Delivery between two processes** ({args.frames} frames at {args.rate:g} Hz, '
          'sensor-data QoS)\n')
    print(delivery_table(sizes, args.frames, args.rate), flush=True)
    if args.soak_s > 0:
        print(f'\n**Soak** (`pipeline`, {args.soak_s:g} s)\n')
        print(soak(args.soak_s, args.width, args.height))
    return 0


if __name__ == '__main__':
    code = run('bench_faults', main)
    # The fault runs leave DDS and GL threads of rclpy/MuJoCo in this process; letting the
    # interpreter's teardown race them ended in std::terminate (exit 134) once in CI. The
    # tables are printed: flush and leave without the C++ static destructors.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
