"""Backend ``bag``: replays this camera's images and camera_info (and its camera_pose) from a
bag written by ``record`` (stewart_vision.recording.replay.BagSource), on a thread of its own,
re-stamped onto the node's clock: recorded order and timing, at ``bag.replay_rate``."""

from __future__ import annotations

import threading
import time

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image

from stewart_vision.camera.sources import with_extrinsics
from stewart_vision.recording.replay import BagError, BagSource, ReplayTimeline, shared_start_ns
from stewart_vision.ros.conversions import ns_to_stamp
from stewart_vision.ros.parameter_spec import Param

SPECS = (
    Param('bag.path', '', 'The bag directory (written by record) to replay'),
    Param('bag.replay_rate', 1.0, 'Replay speed factor (2: twice as fast; stamps follow)',
          min_value=0.01, max_value=100.0),
    Param('bag.replay_start_s', 0.0, 'Node-clock time (s since the epoch) at which the '
          'bag\'s first image is replayed; 0: replay_delay_s after the first bag camera of this '
          'process has a subscriber (cameras in other processes need the same value)',
          min_value=0.0, unit='s'),
    Param('bag.replay_delay_s', 2.0, 'Lead time before the first frame when replay_start_s '
          'is 0 (lets the rest of the graph connect)', min_value=0.0, max_value=600.0, unit='s'),
)


class BagBackend:
    def __init__(self, node):
        self.node = node
        if node.get_parameter('use_sim_time').value:
            raise ValueError('backend bag replays on the system clock (it re-stamps the '
                             'recording onto now): set use_sim_time false (pipeline --no-sim)')
        try:
            self.source = BagSource(node.p['bag.path'], node.name, node.get_namespace())
        except BagError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        camera = self.source.camera_info()
        if node.p['extrinsics_file']:
            camera = with_extrinsics(camera, node.p['extrinsics_file'])
        self.camera = camera
        self.timeline = None
        self.replay_skipped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._replay, name=f'{node.name}_bag',
                                        daemon=True)
        self._thread.start()

    def _timeline(self):
        """The replay's timeline: from replay_start_s, else replay_delay_s after the first
        camera of this process replaying this bag has a subscriber (None if stopped first)."""
        node, p = self.node, self.node.p
        start = int(p['bag.replay_start_s'] * 1e9)
        if not start:
            while not node.image_pub.get_subscription_count():
                if self._stop.wait(0.05):
                    return None
            start = shared_start_ns(p['bag.path'], node.get_clock().now().nanoseconds +
                                    int(p['bag.replay_delay_s'] * 1e9))
        timeline = ReplayTimeline(self.source.origin_ns, start, p['bag.replay_rate'])
        node.get_logger().info(
            f'{node.name}: replaying {self.source.frame_count} frames of '
            f'{self.source.image_topic} from {p["bag.path"]} at {timeline.rate}x; '
            f'recorded stamp {timeline.origin_ns} ns -> {start} ns on this node\'s clock')
        return timeline

    def _replay(self) -> None:
        """Publish each recorded frame when the node clock reaches its replay stamp, stamped
        with it; a frame more than 0.25 s overdue (a replay that joined late) is skipped."""
        node = self.node
        self.timeline = self._timeline()
        if self.timeline is None:
            return
        while (frame := self.source.next_frame()) is not None:
            due = self.timeline.replay_ns(frame.stamp_ns)
            wait = (due - node.get_clock().now().nanoseconds) / 1e9
            if wait > 0 and self._stop.wait(wait):
                return
            if self._stop.is_set():
                return
            if wait < -0.25:
                self.replay_skipped += 1
                continue
            image = deserialize_message(frame.image_cdr, Image)
            info = deserialize_message(frame.info_cdr, CameraInfo)
            image.header.stamp = info.header.stamp = ns_to_stamp(due)
            info.header.frame_id = image.header.frame_id = node.frame_id
            node.image_pub.publish(image)
            node.info_pub.publish(info)
            node.frames += 1
            node.frame_rate.tick(time.monotonic())
        node.get_logger().info(f'{node.name}: end of bag ({node.frames} frames replayed, '
                               f'{self.replay_skipped} skipped as overdue)')

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.source.close()
