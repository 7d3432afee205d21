"""Backend ``bag``: replays this camera's images and camera_info (and its camera_pose) from a
bag written by ``record`` (stewart_vision.recording.replay.BagSource), on a thread of its own,
re-stamped onto the node's clock: recorded order and timing, at ``bag.replay_rate``.

A bag of another driver: ``bag.topic`` names the image topic (``/usb_cam/image_raw/compressed``)
and ``bag.camera_info_topic`` its camera_info (default: the one beside it). The lens published
is the recorded camera_info unless the node has its own (an explicit camera_info_url or
camera_info_file, or one set with set_camera_info); a bag without camera_info needs one (the
default ``~/.ros/camera_info/<camera_name>.yaml`` counts then). The camera pose: extrinsics_file,
else the recorded camera_pose."""

from __future__ import annotations

import threading
import time

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image

from stewart_vision.camera.sources import with_extrinsics
from stewart_vision.recording.replay import BagError, BagSource, ReplayTimeline, shared_start_ns
from stewart_vision.ros.conversions import camera_info_msg, ns_to_stamp
from stewart_vision.ros.node_specs import Param
from stewart_vision.ros.topics import frame_from_msg

SPECS = (
    Param('bag.path', '', 'The bag directory (written by record, or a rosbag2 MCAP bag of '
          'another driver) to replay'),
    Param('bag.topic', '', 'The image topic to replay (sensor_msgs/Image or CompressedImage), '
          'e.g. /usb_cam/image_raw/compressed; empty: this camera\'s own, '
          '<namespace>/<camera_name>/image_raw (else image_raw/compressed)'),
    Param('bag.camera_info_topic', '', 'Its sensor_msgs/CameraInfo topic; empty: camera_info '
          'beside bag.topic (/usb_cam/camera_info), or this camera\'s own; none in the bag: '
          'camera_info_url / camera_info_file'),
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
        p = node.p
        try:
            self.source = BagSource(p['bag.path'], node.name, node.get_namespace(),
                                    topic=p['bag.topic'], info_topic=p['bag.camera_info_topic'])
        except BagError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        try:
            self.camera = with_extrinsics(self._lens(), p['extrinsics_file'])
        except ValueError:
            self.source.close()
            raise
        self.skipped_size = 0

        self.timeline = None
        self.replay_skipped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._replay, name=f'{node.name}_bag',
                                        daemon=True)
        self._thread.start()

    def _lens(self):
        """The recorded camera_info's camera, or the node's own calibration where it has one
        it was given (or the bag has none)."""
        node, source = self.node, self.source
        recorded = source.camera_info()
        own, origin = node.calibration()
        if own is not None and (origin in ('url', 'file') or recorded is None):
            node.camera_overridden = True
            pose = source.recorded_pose()
            return own if pose is None else own.with_pose(pose)
        if recorded is None:
            raise ValueError(f'{node.name}: bag {node.p["bag.path"]} has no camera_info for '
                             f'{source.image_topic}: set camera_info_file or camera_info_url '
                             '(or bag.camera_info_topic)')
        return recorded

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
            image.header.stamp = ns_to_stamp(due)
            image.header.frame_id = node.frame_id
            camera = node.camera
            if (image.width, image.height) != (camera.width, camera.height):
                self.skipped_size += 1
                node.get_logger().error(
                    f'{node.name}: bag image is {image.width}x{image.height} but the '
                    f'calibration is {camera.width}x{camera.height}: frame not replayed '
                    f'({self.skipped_size} so far)', throttle_duration_sec=5.0)
                continue
            if node.camera_overridden or frame.info_cdr is None:
                info = camera_info_msg(camera, image.header)
            else:
                info = deserialize_message(frame.info_cdr, CameraInfo)
                info.header = image.header
            try:
                frame = frame_from_msg(image)
            except ValueError as exc:     # an encoding msg_to_image does not read
                frame = None
                node.get_logger().error(f'{node.name}: {exc}', throttle_duration_sec=5.0)
            if frame is None:
                # As recorded, through DDS only: a subscriber reports the image it cannot read.
                node.image_pub.publish_message(image)
            else:
                node.image_pub.publish(frame, image)     # DDS: the message as recorded
            node.info_pub.publish(info)
            if frame is not None and node.compressed_pub.get_subscription_count():
                node.publish_compressed(image.header, frame.image)
            node.frames += 1
            node.frame_rate.tick(time.monotonic())
        node.get_logger().info(f'{node.name}: end of bag ({node.frames} frames replayed, '
                               f'{self.replay_skipped} skipped as overdue)')

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.source.close()
