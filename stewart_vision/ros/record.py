"""``ros2 run stewart_vision record``: records a session as a rosbag2 bag (MCAP storage).

Subscribes each topic (relative names resolve in the node's namespace, default /stewart) as
soon as a publisher of it appears, with QoS that matches the publishers' (best effort where
one offers best effort, transient local for latched topics such as camera_pose), and writes
each message as received (CDR, stamped with its receive time on the system clock) through
stewart_vision.recording.bag_writer. The publishers' offered QoS go into the bag's metadata.
Prints a progress line once a second; stops on Ctrl-C, SIGTERM or ``--duration``, and closes
the bag (MCAP summary + metadata.yaml). A bag whose recorder was killed is repaired with
``record --repair DIR``.

``--compressed`` records each camera's images as ``<camera>/image_raw/compressed``
(sensor_msgs/CompressedImage) instead of ``image_raw``: the compressed topic as published when
someone publishes it (image_transport's compressed plugin), else the raw images encoded here as
JPEG (``--jpeg-quality``, default 90) and written under the compressed topic's name, in
image_transport's format (``rgb8; jpeg compressed bgr8``), with the raw publishers' QoS. Which
of the two is decided when the topic is first seen (a compressed publisher that appears later
is not switched to); the progress line counts the frames encoded here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.geometry.platform import load_platform
from stewart_vision.recording.bag_writer import BagWriter, OfferedQos, repair_bag

USAGE = '''usage: record --output DIR [--duration S] [--compressed] [TOPIC ...] [--ros-args ...]
       record --repair DIR

  --output DIR    the bag directory to create (metadata.yaml + DIR.mcap)
  --duration S    stop after S seconds (default: until Ctrl-C or SIGTERM)
  TOPIC ...       topics to record (relative names resolve in the namespace, default
                  /stewart; set it with --ros-args -r __ns:=/other); default: the session
                  topics below
  --compressed    each camera's images as <camera>/image_raw/compressed (JPEG): the
                  compressed topic if published, else image_raw encoded here
  --jpeg-quality Q  JPEG quality of the images encoded here (1-100, default 90)
  --repair DIR    rewrite a bag whose recorder was killed as a complete bag
  --quiet         no progress line

Default topics: per camera image_raw, camera_info, camera_pose, marker; pose,
pose_with_covariance, twist, leg_lengths, /diagnostics, ground_truth/pose,
ground_truth/leg_lengths, /clock (each recorded once a publisher of it appears).
'''

SESSION_TOPICS = ('pose', 'pose_with_covariance', 'twist', 'leg_lengths', '/diagnostics',
                  'ground_truth/pose', 'ground_truth/leg_lengths', '/clock')
CAMERA_TOPICS = ('image_raw', 'camera_info', 'camera_pose', 'marker')
COMPRESSED_SUFFIX = '/compressed'
IMAGE_TYPE = 'sensor_msgs/msg/Image'
COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
# A subscription deep enough that a burst (three cameras' frames at once) is not lost.
RECORD_DEPTH = 10


def default_topics(cameras: tuple[str, ...], compressed: bool = False) -> list[str]:
    """What a session needs to be re-run and judged (relative names); with ``compressed`` the
    images as ``image_raw/compressed``."""
    leaves = [f'image_raw{COMPRESSED_SUFFIX}' if compressed and t == 'image_raw' else t
              for t in CAMERA_TOPICS]
    return [f'{c}/{t}' for c in cameras for t in leaves] + list(SESSION_TOPICS)


def parse(argv):
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    parser = argparse.ArgumentParser(prog='record', usage=USAGE, add_help=False)
    parser.add_argument('-h', '--help', action='store_true')
    parser.add_argument('-o', '--output', default='')
    parser.add_argument('--duration', type=float, default=0.0)
    parser.add_argument('--repair', default='')
    parser.add_argument('--quiet', action='store_true')
    parser.add_argument('--compressed', action='store_true')
    parser.add_argument('--jpeg-quality', type=int, default=90)
    parser.add_argument('topics', nargs='*')
    return parser.parse_args(user)


def _ns(duration) -> int | None:
    ns = duration.nanoseconds
    return None if ns <= 0 or ns >= 2**63 - 1 or ns >= 2147483647 * 10**9 else ns


def offered_qos(info) -> OfferedQos:
    """One publisher's QoS (rclpy TopicEndpointInfo) as the bag writer's plain values."""
    q = info.qos_profile
    return OfferedQos(reliable=q.reliability == ReliabilityPolicy.RELIABLE,
                      transient_local=q.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                      depth=int(q.depth), keep_all=q.history == HistoryPolicy.KEEP_ALL,
                      deadline_ns=_ns(q.deadline), lifespan_ns=_ns(q.lifespan),
                      liveliness_lease_ns=_ns(q.liveliness_lease_duration))


def subscription_qos(offered: list[OfferedQos]) -> QoSProfile:
    """QoS that connects to every publisher: best effort if one offers it, transient local
    only if all offer it (then the latched value is received too)."""
    reliable = all(q.reliable for q in offered)
    latched = all(q.transient_local for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def message_class(msgtype: str):
    """'sensor_msgs/msg/Image' -> sensor_msgs.msg.Image."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecordNode(BaseNode):
    """Subscribes the wanted topics as their publishers appear and writes them to ``writer``."""

    def __init__(self, writer: BagWriter, topics: list[str], printer=print,
                 jpeg_quality: int = 90, **kwargs):
        super().__init__('record', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        self.writer = writer
        self.jpeg_quality = int(jpeg_quality)
        self.encoded = self.encode_failed = 0
        self.printer = printer
        self.wanted = [self.resolve_topic_name(t) for t in topics]
        self.subscribed: dict[str, object] = {}
        self.started = time.monotonic()
        self._discover()
        self.create_timer(0.5, self._discover)

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.subscribed:
                continue
            if topic not in types:
                raw = topic[:-len(COMPRESSED_SUFFIX)]
                if (topic.endswith(f'/image_raw{COMPRESSED_SUFFIX}')
                        and types.get(raw, [None])[0] == IMAGE_TYPE):
                    self._encode_from(topic, raw)
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            msgtype = types[topic][0]
            if not self.writer.knows_type(msgtype):
                self.get_logger().warn(f'{topic}: {msgtype} is unknown to the bag writer; '
                                       'not recorded')
                self.subscribed[topic] = None
                continue
            offered = [offered_qos(p) for p in pubs]
            self.writer.add_topic(topic, msgtype, offered)
            self.subscribed[topic] = self.create_subscription(
                message_class(msgtype), topic, lambda data, t=topic: self._on_message(t, data),
                subscription_qos(offered), raw=True)

    def _encode_from(self, topic: str, raw: str) -> None:
        """Nobody publishes ``topic`` (``.../image_raw/compressed``) but ``raw`` is published:
        record raw's images encoded as JPEG under ``topic``."""
        pubs = self.get_publishers_info_by_topic(raw)
        if not pubs:
            return
        from sensor_msgs.msg import Image
        offered = [offered_qos(p) for p in pubs]
        self.writer.add_topic(topic, COMPRESSED_TYPE, offered)
        self.subscribed[topic] = self.create_subscription(
            Image, raw, lambda msg, t=topic: self._on_raw_image(t, msg),
            subscription_qos(offered))

    def _on_raw_image(self, topic: str, msg) -> None:
        from rclpy.serialization import serialize_message
        from stewart_vision.ros.conversions import encode_compressed, msg_to_image
        received = time.time_ns()
        try:
            out = encode_compressed(msg_to_image(msg), msg.header, 'jpeg', self.jpeg_quality)
        except ValueError as exc:
            self.encode_failed += 1
            self.get_logger().warn(f'{topic}: image not recorded: {exc}',
                                   throttle_duration_sec=5.0)
            return
        self.encoded += 1
        self.writer.write(topic, received, serialize_message(out))

    def _on_message(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, time.time_ns(), data)

    def progress(self) -> str:
        s = self.writer.stats
        active = sum(1 for v in self.subscribed.values() if v is not None)
        return (f'record: {s.messages} messages, {s.bytes / 1e6:.1f} MB, '
                f'{time.monotonic() - self.started:.1f} s recorded, {active}/{len(self.wanted)}'
                ' topics' + (f', {self.encoded} images encoded as JPEG here'
                             if self.encoded or self.encode_failed else '')
                + (f', {self.encode_failed} not encodable' if self.encode_failed else ''))


def run_repair(path: str) -> int:
    try:
        count = repair_bag(path)
    except ValueError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        return 2
    print(f'record: repaired {path}: {count} messages recovered')
    return 0


def main(args=None) -> int:
    argv = list(args if args is not None else sys.argv)
    try:
        opts = parse(argv)
    except SystemExit:
        return 2
    if opts.help:
        print(USAGE)
        return 0
    if opts.repair:
        return run_repair(opts.repair)
    if not opts.output:
        print('[ERROR] record needs --output DIR (see --help)', file=sys.stderr)
        return 2
    if not 1 <= opts.jpeg_quality <= 100:
        print(f'[ERROR] --jpeg-quality {opts.jpeg_quality} is not in 1..100', file=sys.stderr)
        return 2
    from stewart_vision.ros import entry
    argv, problem = entry.prepare(argv)      # the shipped transport profile, like every node
    if problem:
        print(f'[ERROR] {problem}', file=sys.stderr)
        return 2
    try:
        writer = BagWriter(opts.output)
    except (ValueError, OSError) as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        return 2
    problem = entry.init(argv)
    if problem:
        writer.close()
        print(f'[ERROR] {problem}', file=sys.stderr)
        return 2
    topics = opts.topics or default_topics(load_platform().cameras.names, opts.compressed)
    if opts.topics and opts.compressed:
        topics = [f'{t}{COMPRESSED_SUFFIX}' if t.endswith('image_raw') else t for t in topics]
    printer = (lambda line: None) if opts.quiet else (lambda line: print(line, flush=True))
    node = RecordNode(writer, topics, printer, jpeg_quality=opts.jpeg_quality)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + opts.duration if opts.duration > 0 else float('inf')
    next_report = time.monotonic() + 1.0
    try:
        while rclpy.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_report:
                next_report += 1.0
                writer.flush()
                printer(node.progress())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - what rclpy raises while a signal shuts it down
        # (a SIGTERM between rclpy.ok() and spin_once: "failed to create timer: the given
        # context is not valid"), as entry.run_node does
        if not entry.stopping():
            raise
    finally:
        final = node.progress()
        writer.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'{final}; wrote {opts.output}', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
