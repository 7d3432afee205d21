"""Runs the detector -> estimator -> IK graph on replayed frame sets for the latency and
throughput benchmarks, in one of three modes:

* ``dds``: the nodes on executor threads in one process, DDS between them (the path before
  intra-process delivery: every frame serialised and deserialised);
* ``inprocess``: the same, with intra-process delivery (stewart_vision.ros.intra_process), as
  in the ``pipeline`` executable;
* ``processes``: each node its own process (``python -m stewart_vision.ros.<node>``), frames
  through DDS with a Fast DDS profile whose shared-memory segment holds a whole frame (one
  written here, :func:`shm_profile_file`, not the shipped config/fastdds_profile.xml).

A player node stands in for the cameras: it publishes each frame set's three images and
camera_info with one stamp at a fixed rate (absolute schedule; both handed over in-process in
the ``inprocess`` mode, as the pipeline's cameras do), for one or more platforms
(namespaces) side by side, and receives ``leg_lengths``. CPU is read from /proc (utime +
stime of this process and of the node processes). DDS stays on loopback.
"""

from __future__ import annotations

import asyncio
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.common import ROOT

MODES = ('dds', 'inprocess', 'processes')

SHM_PROFILE = '''<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profile">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>big_shm</transport_id>
      <type>SHM</type>
      <segment_size>{segment}</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="stewart_bench" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>big_shm</transport_id>
        <transport_id>loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
'''


def shm_profile_file(frame_bytes: int) -> str:
    """A Fast DDS profile with a shared-memory segment for a few frames (UDP on 127.0.0.1)."""
    path = os.path.join(tempfile.gettempdir(), f'stewart_bench_shm_{os.getpid()}.xml')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(SHM_PROFILE.format(segment=max(8 * frame_bytes, 1 << 22)))
    return path


def cpu_seconds(pid: int | str = 'self') -> float:
    """utime + stime of a process from /proc/<pid>/stat, s."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return 0.0


def render_frames(n, width, height, seed, rate=30.0):
    """Frame sets of a smooth trajectory (sim.demo_pose sampled at ``rate``), as a camera at
    that rate sees a moving platform; returns (platform, cameras, sets)."""
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.sim.simulation import PlatformSimulation, demo_pose
    platform = load_platform()
    sets = []
    with PlatformSimulation(platform, width, height) as sim:
        cameras = sim.cameras()
        for i in range(n):
            sim.set_pose(demo_pose(platform, seed + i / rate))
            sets.append({c: sim.render(c) for c in platform.cameras.names})
    return platform, cameras, sets


def save_frames(folder, cameras, sets) -> None:
    """Frame sets in the layout of ``benchmarks.bench_accuracy --save-frames``."""
    os.makedirs(folder, exist_ok=True)
    names = list(cameras)
    cam0 = cameras[names[0]]
    meta = {'width': cam0.width, 'height': cam0.height}
    for n, c in cameras.items():
        meta[f'{n}_k'] = c.k
        meta[f'{n}_position'] = c.pose.position
        meta[f'{n}_quaternion'] = c.pose.quaternion
    np.savez(os.path.join(folder, 'meta.npz'), **meta)
    for i, s in enumerate(sets):
        np.savez(os.path.join(folder, f'set_{i:04d}.npz'), **s)


def load_frames(folder):
    """Frame sets saved by ``benchmarks.bench_accuracy --save-frames DIR`` (or save_frames):
    meta.npz holds the cameras, every other .npz one frame set (an image per camera)."""
    from stewart_vision.camera.model import CameraModel
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.geometry.pose import Pose
    platform = load_platform()
    names = platform.cameras.names
    meta_path = os.path.join(folder, 'meta.npz')
    files = sorted(f for f in glob.glob(os.path.join(folder, '*.npz')) if f != meta_path)
    if not os.path.exists(meta_path) or not files:
        raise SystemExit(f'{folder} holds no frames saved by benchmarks.bench_accuracy '
                         '--save-frames')
    meta = np.load(meta_path)
    w, h = int(meta['width']), int(meta['height'])
    cameras = {n: CameraModel(n, w, h, meta[f'{n}_k'], None,
                              Pose(meta[f'{n}_position'], meta[f'{n}_quaternion']))
               for n in names}
    sets = []
    for f in files:
        d = np.load(f)
        sets.append({n: np.ascontiguousarray(d[n]) for n in names})
    return platform, cameras, sets


def _timed(obj, name, log, key_fn):
    original = getattr(obj, name)

    def wrapper(*args):
        t0 = time.perf_counter()
        try:
            return original(*args)
        finally:
            log.append((key_fn(*args), t0, time.perf_counter()))
    setattr(obj, name, wrapper)


def run_graph(mode, platform, cameras, sets, rate, n_sets, namespaces=('/stewart',),
              warmup=10, foxglove=False, barrier=None):
    """Publish ``n_sets`` frame sets (after ``warmup``) at ``rate`` to each namespace's graph.
    ``foxglove``: a viewer node beside each graph (as ``pipeline --foxglove`` runs it) and a
    Foxglove client, in a process of its own, watching every channel of each. ``barrier``:
    called once a set period after the warm-up is done (every graph has produced leg lengths);
    warm-up sets go on until it returns True (graphs in several processes start their measured
    sets together, :class:`FileBarrier`).

    Returns {'ns': {namespace: {'published': {stamp: t}, 'received': {stamp: t},
    'detect': [...], 'fuse': [...], 'ik': [...]}}, 'cpu_s', 'wall_s', 'mode',
    'client_msgs'}.
    """
    if mode not in MODES:
        raise SystemExit(f'mode {mode!r} is not one of {MODES}')
    if foxglove and mode == 'processes':
        raise SystemExit('foxglove: the viewer runs beside the nodes in one process')
    names = platform.cameras.names
    h, w = sets[0][names[0]].shape[:2]
    children = []
    if mode == 'processes':
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = shm_profile_file(w * h * 3)
    from stewart_vision.ros import intra_process, topics
    from stewart_vision.ros.spinning import NodeThreads
    from stewart_vision.ros.transport import reuse_frame_memory
    reuse_frame_memory()        # as entry.prepare does in every executable (and node process)
    intra_process.set_enabled(mode == 'inprocess')
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from stewart_vision.ros.conversions import (camera_info_msg, ns_to_stamp, pose_to_msg,
                                                stamp_to_ns)
    from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS

    rclpy.init()
    nodes, per_ns = [], {}
    player = rclpy.create_node('frame_player', namespace='/bench')
    nodes.append(player)
    for ns in namespaces:
        rec = {'published': {}, 'received': {}, 'detect': [], 'fuse': [], 'ik': []}
        per_ns[ns] = rec
        if mode == 'processes':
            env = dict(os.environ, PYTHONPATH=ROOT)
            for module in ('marker_detector', 'pose_estimator', 'inverse_kinematics'):
                children.append(subprocess.Popen(
                    [sys.executable, '-m', f'stewart_vision.ros.{module}', '--ros-args',
                     '-r', f'__ns:={ns}', '--log-level', 'warn'], env=env))
        else:
            from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
            from stewart_vision.ros.marker_detector import MarkerDetectorNode
            from stewart_vision.ros.pose_estimator import PoseEstimatorNode
            det = MarkerDetectorNode(namespace=ns)
            est = PoseEstimatorNode(namespace=ns)
            ik = InverseKinematicsNode(namespace=ns)
            _timed(det, '_on_image', rec['detect'],
                   lambda c, m: (stamp_to_ns(m.header.stamp), c))
            _timed(est, '_fuse', rec['fuse'], lambda fs: fs.stamp_ns)
            _timed(ik, '_on_pose', rec['ik'], lambda m: stamp_to_ns(m.header.stamp))
            nodes += [det, est, ik]
            if foxglove:
                from rclpy.parameter import Parameter
                from stewart_vision.ros.viewer import ViewerNode
                nodes.append(ViewerNode(namespace=ns, parameter_overrides=[
                    Parameter('foxglove_port', value=0)]))
        rec['img'] = {c: topics.publisher(player, topics.FRAME, f'{ns}/{c}/image_raw',
                                          SENSOR_QOS) for c in names}
        # camera_info in-process too, as the pipeline's cameras publish it
        rec['info'] = {c: topics.publisher(player, topics.CAMERA_INFO, f'{ns}/{c}/camera_info',
                                           SENSOR_QOS) for c in names}
        rec['pose'] = {c: player.create_publisher(PoseStamped, f'{ns}/{c}/camera_pose',
                                                  LATCHED_QOS) for c in names}
        received = rec['received']
        player.create_subscription(
            JointState, f'{ns}/leg_lengths',
            lambda m, r=received: r.__setitem__(stamp_to_ns(m.header.stamp),
                                                time.perf_counter()), RESULT_QOS)
        for c in names:
            msg = PoseStamped()
            msg.header.frame_id = 'base_link'
            msg.pose = pose_to_msg(cameras[c].pose)
            rec['pose'][c].publish(msg)
    spin = NodeThreads(nodes)
    clients = []
    for node in nodes:
        if getattr(node, 'foxglove_port', None):
            clients.append(FoxgloveClient(node.foxglove_port))
            clients[-1].start()
    frozen = [{c: intra_process.readonly(s[c]) for c in names} for s in sets]

    def publish_set(i, measured):
        frame_set = frozen[i % len(frozen)]
        stamp_ns = player.get_clock().now().nanoseconds   # the nodes run on wall time
        stamp = ns_to_stamp(stamp_ns)
        for rec in per_ns.values():
            for c in names:
                header = Header(stamp=stamp, frame_id=f'{c}_optical_frame')
                rec['info'][c].publish(camera_info_msg(cameras[c], header))
            for c in names:
                header = Header(stamp=stamp, frame_id=f'{c}_optical_frame')
                rec['img'][c].publish(topics.Frame(header, frame_set[c]))
            if measured:     # the time of this graph's last image
                rec['published'][stamp_ns] = time.perf_counter()

    period = 1.0 / rate
    try:
        # Warm-up (not measured): discovery, node processes starting, the first (cold)
        # estimate; until every graph has produced leg lengths (at most 90 s).
        end = time.monotonic() + 90
        i = 0
        while i < warmup or (time.monotonic() < end and not all(
                rec['received'] for rec in per_ns.values())) or (
                barrier is not None and not barrier()):
            publish_set(i, False)
            i += 1
            time.sleep(period)
        time.sleep(0.5)
        cpu0 = {'self': cpu_seconds()}
        cpu0.update({p.pid: cpu_seconds(p.pid) for p in children})
        t_start = next_t = time.perf_counter()
        for i in range(n_sets):
            publish_set(i, True)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        wall = time.perf_counter() - t_start
        cpu = cpu_seconds() - cpu0['self'] + sum(cpu_seconds(p.pid) - cpu0[p.pid]
                                                 for p in children)
        time.sleep(1.0)
    finally:
        for client in clients:
            client.stop()
        spin.stop()
        for p in children:
            p.terminate()
        for p in children:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
        rclpy.try_shutdown()
    for rec in per_ns.values():
        for k in ('img', 'info', 'pose'):
            rec.pop(k)
        rec['received'] = {s: t for s, t in rec['received'].items() if s in rec['published']}
    errors = [c.error for c in clients if c.error]
    if errors:
        raise SystemExit(f'Foxglove client: {errors[0]}')
    return {'mode': mode, 'ns': per_ns, 'cpu_s': cpu, 'wall_s': wall,
            'client_msgs': sum(c.received for c in clients)}


def stage_rows(rec) -> dict[str, list[float]]:
    """Per-set stage times (s) of one namespace's record (stage rows need the nodes in this
    process; only the end to end to leg_lengths received exists for every mode)."""
    detect = {}
    for (stamp, cam), t0, t1 in rec['detect']:
        detect.setdefault(stamp, []).append((t0, t1))
    fuse = {s: (t0, t1) for s, t0, t1 in rec['fuse']}
    ikt = {s: (t0, t1) for s, t0, t1 in rec['ik']}
    rows = {k: [] for k in ('transport (images)', 'detection (3 images)',
                            'detection per image', 'transport + sync (markers)',
                            'estimation', 'transport (pose)', 'IK + publishing',
                            'end to end (last image to leg lengths published)',
                            'end to end (to leg_lengths received)')}
    for stamp, t_pub in rec['published'].items():
        if stamp in rec['received']:
            rows['end to end (to leg_lengths received)'].append(rec['received'][stamp] - t_pub)
        if stamp not in fuse or stamp not in ikt or len(detect.get(stamp, [])) < 3:
            continue
        d = sorted(detect[stamp])
        rows['transport (images)'].append(d[-1][0] - t_pub)
        rows['detection (3 images)'].append(sum(t1 - t0 for t0, t1 in d))
        rows['detection per image'].extend(t1 - t0 for t0, t1 in d)
        rows['transport + sync (markers)'].append(fuse[stamp][0] - d[-1][1])
        rows['estimation'].append(fuse[stamp][1] - fuse[stamp][0])
        rows['transport (pose)'].append(ikt[stamp][0] - fuse[stamp][1])
        rows['IK + publishing'].append(ikt[stamp][1] - ikt[stamp][0])
        rows['end to end (last image to leg lengths published)'].append(
            ikt[stamp][1] - t_pub)
    return rows


def _client_session(port: int, ready, watch, stop, result) -> None:
    """While ``watch`` is set, subscribes every channel the server advertises, and
    unsubscribes them while it is clear (``ready`` once the first advertisement is answered);
    counts what arrives until ``stop`` is set; puts (messages, bytes, error) on ``result``."""
    async def session():
        import websockets
        async with websockets.connect(f'ws://127.0.0.1:{port}', max_size=None,
                                      subprotocols=['foxglove.sdk.v1',
                                                    'foxglove.websocket.v1']) as ws:
            channels, subscribed = set(), set()
            while not stop.is_set():
                if watch.is_set() and channels - subscribed:
                    new = sorted(channels - subscribed)
                    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                        {'id': cid, 'channelId': cid} for cid in new]}))
                    subscribed.update(new)
                elif not watch.is_set() and subscribed:
                    await ws.send(json.dumps({'op': 'unsubscribe',
                                              'subscriptionIds': sorted(subscribed)}))
                    subscribed.clear()
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.05)
                except asyncio.TimeoutError:
                    continue
                if isinstance(msg, bytes):
                    counts[0] += 1
                    counts[1] += len(msg)
                    continue
                data = json.loads(msg)
                if data.get('op') == 'advertise':
                    channels.update(c['id'] for c in data['channels'])
                    ready.set()
    counts, error = [0, 0], None
    try:
        asyncio.run(session())
    except Exception as exc:  # noqa: BLE001 - reported in the table
        error = repr(exc)
    result.put((counts[0], counts[1], error))


class FoxgloveClient:
    """A Foxglove client in a process of its own, as Foxglove's app is: its decoding does not
    share the pipeline's interpreter."""

    def __init__(self, port: int):
        import multiprocessing
        mp = multiprocessing.get_context('spawn')
        self._ready, self._stop, self._result = mp.Event(), mp.Event(), mp.Queue()
        self.watch = mp.Event()
        self.watch.set()
        self._process = mp.Process(target=_client_session, daemon=True, args=(
            port, self._ready, self.watch, self._stop, self._result))
        self.received, self.bytes, self.error = 0, 0, None

    def start(self, timeout_s: float = 30.0) -> None:
        """Starts the process and waits until it has the server's channels."""
        self._process.start()
        if not self._ready.wait(timeout_s):
            self.error = f'the client got no channels within {timeout_s:g} s'

    def stop(self, timeout_s: float = 5.0) -> None:
        import queue
        self._stop.set()
        try:
            received, size, error = self._result.get(timeout=timeout_s)
            self.received, self.bytes = received, size
            self.error = self.error or error          # the first error is the one to tell
        except queue.Empty:
            self.error = self.error or 'the client process did not report'
        self._process.join(timeout=1.0)
        if self._process.is_alive():
            self._process.kill()


def stats_ms(values_s):
    """(median, p99) in ms; NaN when empty."""
    a = np.asarray(values_s, dtype=float) * 1e3
    return (float(np.median(a)), float(np.percentile(a, 99))) if a.size else (np.nan, np.nan)


def finish_child(result: dict) -> None:
    """Print a child's JSON result and leave at once (no interpreter teardown racing the
    rclpy threads)."""
    import json
    print(json.dumps(result), flush=True)
    sys.stderr.flush()
    os._exit(0)


class FileBarrier:
    """A start line for benchmark children in separate processes: calling it marks this
    child ready (``<folder>/ready_<name>``) and is True once the parent has written
    ``<folder>/go`` (:func:`run_children`), or ``timeout_s`` after the first call."""

    def __init__(self, folder: str, name: str, timeout_s: float = 120.0):
        self.folder, self.name, self.timeout_s, self._since = folder, name, timeout_s, None

    def __call__(self) -> bool:
        if self._since is None:
            self._since = time.monotonic()
            open(os.path.join(self.folder, f'ready_{self.name}'), 'w').close()
        return (os.path.exists(os.path.join(self.folder, 'go'))
                or time.monotonic() - self._since > self.timeout_s)


def run_children(module: str, arg_lists: list[list[str]], timeout_s: float = 150.0) -> list:
    """Run several of a benchmark's children at once, each ``python -m <module> --child ...
    --child-barrier DIR --child-name <k>`` (k = 0, 1, ...): they warm up side by side, and when
    every one is ready (:class:`FileBarrier`), or ``timeout_s`` passed, ``DIR/go`` starts their
    measured sets together. Returns the JSON each printed last, in order."""
    import json
    with tempfile.TemporaryDirectory() as folder:
        procs = [subprocess.Popen([sys.executable, '-m', module, *args, '--child-barrier',
                                   folder, '--child-name', str(k)], cwd=ROOT,
                                  stdout=subprocess.PIPE, text=True)
                 for k, args in enumerate(arg_lists)]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and all(p.poll() is None for p in procs) and not all(
                os.path.exists(os.path.join(folder, f'ready_{k}')) for k in range(len(procs))):
            time.sleep(0.05)
        open(os.path.join(folder, 'go'), 'w').close()
        outs = [p.communicate()[0] for p in procs]
    results = []
    for p, args, out in zip(procs, arg_lists, outs):
        lines = [ln for ln in out.splitlines() if ln.startswith('{')]
        if not lines:
            raise SystemExit(f'{module} {" ".join(args)} failed (exit {p.returncode})')
        results.append(json.loads(lines[-1]))
    return results


def run_child(module: str, args: list[str]) -> dict:
    """Run a benchmark's single-mode child, ``python -m <module> --child ...`` from the
    repository root (a fresh process: rclpy and the intra-process switch start clean), and
    return the JSON it printed last."""
    import json
    out = subprocess.run([sys.executable, '-m', module, *args], cwd=ROOT,
                         stdout=subprocess.PIPE, text=True, check=False)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if not lines:
        raise SystemExit(f'{module} {" ".join(args)} failed '
                         f'(exit {out.returncode})')
    return json.loads(lines[-1])
