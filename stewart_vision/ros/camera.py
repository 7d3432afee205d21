"""Camera-publisher node: one per camera (camera_a, camera_b, camera_c).

Publishes ``<camera>/image_raw`` (sensor_msgs/Image, rgb8) and ``<camera>/camera_info``
(sensor_msgs/CameraInfo) with one header: the stamp of the scene state the image shows and
frame_id ``<camera>_optical_frame``; and ``<camera>/camera_pose`` (geometry_msgs/PoseStamped,
latched: T_base_optical in base_link, when known).

Backends: ``mujoco`` renders the simulated platform: with ``trigger: sync`` at each
ground-truth pose the sim publishes (``ground_truth/pose``; the sim's frame trigger, so the
three cameras share stamps), with ``trigger: free_running`` at its own capture times
``phase_s + k / rate_hz`` (+- ``jitter_s``) of sim time, showing the plate at that instant
(interpolated in the sim's per-tick ``ground_truth/pose_tick``), as a webcam would;
``v4l2`` reads a real camera, ``file`` replays a folder of images or a video, ``bag``
replays this camera's images and camera_info (and its camera_pose) from a bag written by
``record``, re-stamped onto this node's clock (stewart_vision.recording.replay: recorded order
and timing, ``replay_rate``).
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.camera.model import load_camera_info, load_extrinsics
from stewart_vision.camera.sources import (CameraSourceError, FileSource, V4l2Source,
                                           check_camera_matches)
from stewart_vision.monitoring.status import WARN, FrequencyStatus, Status
from stewart_vision.monitoring.stream_rate import DropCounter
from stewart_vision.sim.interpolation import FreeRunningClock, PoseHistory
from stewart_vision.sim.source import MujocoSource
from stewart_vision.sim.webcam import ENCODINGS
from stewart_vision.ros.conversions import (camera_info_msg, msg_to_pose, ns_to_stamp,
                                            pose_to_msg, stamp_to_ns)
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import intra_process
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import LATCHED_QOS, QOS_CHOICES, RESULT_QOS, image_qos
from stewart_vision.ros.parameter_spec import Param
from stewart_vision.ros.shared_params import PLATFORM_FILE, check_camera_names
from stewart_vision.ros.sim import TICK_QOS
from stewart_vision.geometry.platform import load_platform

SPECS = (
    Param('camera_name', 'camera_a', 'Camera name: topics are <camera_name>/image_raw etc.'),
    Param('backend', 'mujoco', 'Image source', choices=('mujoco', 'v4l2', 'file', 'bag')),
    Param('width', 640, 'Image width', min_value=16, max_value=8192, unit='px'),
    Param('height', 480, 'Image height', min_value=12, max_value=8192, unit='px'),
    Param('rate_hz', 10.0, 'Frame rate of the v4l2 and file backends and of a free-running '
          'mujoco camera (a triggered one follows the sim\'s frame_rate_hz)', min_value=0.1,
          max_value=240.0, unit='Hz'),
    Param('trigger', 'sync', 'mujoco: sync: a frame at every sim frame trigger (shared stamps); '
          'free_running: frames at this camera\'s own times on sim time',
          choices=('sync', 'free_running')),
    Param('phase_s', 0.0, 'mujoco free_running: capture times are phase_s + k / rate_hz',
          min_value=0.0, max_value=10.0, unit='s'),
    Param('jitter_s', 0.0, 'mujoco free_running: each capture time moves by a uniform random '
          'offset within +-jitter_s', min_value=0.0, max_value=0.1, unit='s'),
    Param('qos', 'sensor_data', 'QoS of image_raw and camera_info', choices=QOS_CHOICES),
    Param('supersample', 1, 'mujoco: render this many times larger and average down '
          '(pixel-area integration)', min_value=1, max_value=4),
    Param('encoding', 'rgb8', 'mujoco: the colour format of the simulated webcam: rgb8 (as '
          'rendered), yuyv (4:2:2 chroma) or mjpeg (JPEG at jpeg_quality, 4:2:0 chroma); '
          'published as rgb8, as a driver decodes it', choices=ENCODINGS),
    Param('jpeg_quality', 80, 'mujoco, encoding mjpeg: JPEG quality', min_value=1,
          max_value=100),
    Param('distortion', (0.0, 0.0, 0.0, 0.0, 0.0), 'mujoco: render through a plumb_bob lens '
          '(k1, k2, p1, p2, k3); camera_info carries the same coefficients'),
    PLATFORM_FILE,
    Param('device', '/dev/video0', 'v4l2: capture device'),
    Param('camera_info_file', '', 'v4l2/file: camera_calibration_parsers YAML (required)'),
    Param('extrinsics_file', '', 'v4l2/file: YAML with this camera\'s pose in the base frame '
          '(calibrate_extrinsics); empty: no camera_pose'),
    Param('file_path', '', 'file: a folder of images (sorted by name) or a video file'),
    Param('loop', True, 'file: start again at the end'),
    Param('bag_path', '', 'bag: the bag directory (written by record) to replay'),
    Param('replay_rate', 1.0, 'bag: replay speed factor (2: twice as fast; stamps follow)',
          min_value=0.01, max_value=100.0),
    Param('replay_start_s', 0.0, 'bag: node-clock time (s since the epoch) at which the '
          'bag\'s first image is replayed; 0: replay_delay_s after the first bag camera of this '
          'process has a subscriber (cameras in other processes need the same value)',
          min_value=0.0, unit='s'),
    Param('replay_delay_s', 2.0, 'bag: lead time before the first frame when replay_start_s '
          'is 0 (lets the rest of the graph connect)', min_value=0.0, max_value=600.0, unit='s'),
)
SUMMARY = ('camera: publishes one camera\'s images and camera_info (mujoco, v4l2, file or '
           'bag).')


class CameraNode(BaseNode):
    def __init__(self, **kwargs):
        namespace = kwargs.pop('namespace', '/stewart')
        probe = kwargs.pop('camera_name', None)
        super().__init__(probe or 'camera', namespace=namespace, **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.name = check_camera_names([self.p['camera_name']], self.platform)[0]
        self.frame_id = f'{self.name}_optical_frame'
        qos = image_qos(self.p['qos'])
        self.image_pub = intra_process.publisher(   # in-process: the array, no serialising
            self, self.create_publisher(Image, f'{self.name}/image_raw', qos))
        self.info_pub = intra_process.publisher(   # in-process too (the viewer polls it)
            self, self.create_publisher(CameraInfo, f'{self.name}/camera_info', qos))
        self.pose_pub = self.create_publisher(PoseStamped, f'{self.name}/camera_pose',
                                              LATCHED_QOS)
        self.frames = self.dropped = 0
        self.frame_rate = FrequencyStatus(None)
        self.drop_rate = FrequencyStatus(None)      # frames dropped per second
        self.triggers = DropCounter()               # sync: the frame triggers' stamps
        self._sim_clock = bool(self.get_parameter('use_sim_time').value)
        self.diagnostics = Updater(self)
        self.diagnostics.add(self.name, self._status)
        backend = self.p['backend']
        if backend == 'mujoco':
            if len(self.p['distortion']) != 5:
                raise ValueError('distortion needs five plumb_bob coefficients k1 k2 p1 p2 k3')
            try:
                self.source = MujocoSource(self.platform, self.name, self.p['width'],
                                           self.p['height'], self.p['supersample'],
                                           self.p['distortion'], encoding=self.p['encoding'],
                                           jpeg_quality=self.p['jpeg_quality'])
            except CameraSourceError as exc:
                raise ValueError(f'{self.name}: {exc}') from None
            self.camera = self.source.camera
            if self.p['trigger'] == 'free_running':
                self.free_run = FreeRunningClock(self.p['rate_hz'], self.p['phase_s'],
                                                 self.p['jitter_s'], seed=self.name)
                self.scene = PoseHistory()
                self.create_subscription(PoseStamped, 'ground_truth/pose_tick',
                                         self._on_tick, TICK_QOS)
            else:
                self.create_subscription(PoseStamped, 'ground_truth/pose',
                                         self._on_scene_state, RESULT_QOS)
        elif backend == 'bag':
            self._open_bag()
        else:
            if not self.p['camera_info_file']:
                raise ValueError(f'backend {backend} needs camera_info_file (a '
                                 'camera_calibration_parsers YAML; see calibrate_intrinsics)')
            self.camera = load_camera_info(self.p['camera_info_file'], self.name)
            if self.p['extrinsics_file']:
                poses = load_extrinsics(self.p['extrinsics_file'])
                if self.name not in poses:
                    raise ValueError(f'{self.p["extrinsics_file"]} has no pose for {self.name}')
                self.camera = self.camera.with_pose(poses[self.name])
            try:
                if backend == 'v4l2':
                    self.source = V4l2Source(self.p['device'], self.camera.width,
                                             self.camera.height, self.p['rate_hz'],
                                             lambda: self.get_clock().now().nanoseconds)
                else:
                    self.source = FileSource(self.p['file_path'], self.p['loop'])
            except CameraSourceError as exc:
                raise ValueError(f'{self.name}: {exc}') from None
            self.create_timer(1.0 / self.p['rate_hz'], self._on_timer)
        if self.camera.pose is not None:
            msg = PoseStamped()
            msg.header.frame_id = 'base_link'
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.pose = pose_to_msg(self.camera.pose)
            self.pose_pub.publish(msg)
        self.get_logger().info(f'{self.name}: {backend} {self.camera.width}x'
                               f'{self.camera.height}')

    def _open_bag(self) -> None:
        import threading
        from rclpy.serialization import deserialize_message
        from stewart_vision.recording.replay import BagError, BagSource
        from stewart_vision.ros.conversions import camera_from_info
        if self.get_parameter('use_sim_time').value:
            raise ValueError('backend bag replays on the system clock (it re-stamps the '
                             'recording onto now): set use_sim_time false (pipeline --no-sim)')
        try:
            self.source = BagSource(self.p['bag_path'], self.name, self.get_namespace())
        except BagError as exc:
            raise ValueError(f'{self.name}: {exc}') from None
        frames = self.source.frames()
        first = next(frames)
        frames.close()
        self.camera = camera_from_info(deserialize_message(first.info_cdr, CameraInfo),
                                       self.name)
        if self.p['extrinsics_file']:
            poses = load_extrinsics(self.p['extrinsics_file'])
            if self.name not in poses:
                raise ValueError(f'{self.p["extrinsics_file"]} has no pose for {self.name}')
            self.camera = self.camera.with_pose(poses[self.name])
        elif self.source.pose_cdr is not None:
            recorded = deserialize_message(self.source.pose_cdr, PoseStamped)
            self.camera = self.camera.with_pose(msg_to_pose(recorded.pose))
        self.timeline = None
        self.replay_skipped = 0
        self._replay_stop = threading.Event()
        self._replay_thread = threading.Thread(target=self._replay, name=f'{self.name}_bag',
                                               daemon=True)
        self._replay_thread.start()

    def _replay_timeline(self):
        """The replay's timeline: from replay_start_s, else replay_delay_s after the first
        camera of this process replaying this bag has a subscriber (None if stopped first)."""
        from stewart_vision.recording.replay import ReplayTimeline, shared_start_ns
        start = int(self.p['replay_start_s'] * 1e9)
        if not start:
            while not self.image_pub.get_subscription_count():
                if self._replay_stop.wait(0.05):
                    return None
            start = shared_start_ns(self.p['bag_path'], self.get_clock().now().nanoseconds +
                                    int(self.p['replay_delay_s'] * 1e9))
        timeline = ReplayTimeline(self.source.origin_ns, start, self.p['replay_rate'])
        self.get_logger().info(
            f'{self.name}: replaying {self.source.frame_count} frames of '
            f'{self.source.image_topic} from {self.p["bag_path"]} at {timeline.rate}x; '
            f'recorded stamp {timeline.origin_ns} ns -> {start} ns on this node\'s clock')
        return timeline

    def _replay(self) -> None:
        """Publish each recorded frame when the node clock reaches its replay stamp, stamped
        with it; a frame more than 0.25 s overdue (a replay that joined late) is skipped."""
        from rclpy.serialization import deserialize_message
        from stewart_vision.ros.conversions import ns_to_stamp
        self.timeline = self._replay_timeline()
        if self.timeline is None:
            return
        for frame in self.source.frames():
            due = self.timeline.replay_ns(frame.stamp_ns)
            wait = (due - self.get_clock().now().nanoseconds) / 1e9
            if wait > 0 and self._replay_stop.wait(wait):
                return
            if self._replay_stop.is_set():
                return
            if wait < -0.25:
                self.replay_skipped += 1
                continue
            image = deserialize_message(frame.image_cdr, Image)
            info = deserialize_message(frame.info_cdr, CameraInfo)
            image.header.stamp = info.header.stamp = ns_to_stamp(due)
            info.header.frame_id = image.header.frame_id = self.frame_id
            self.image_pub.publish(image)
            self.info_pub.publish(info)
            self.frames += 1
            self.frame_rate.tick(time.monotonic())
        self.get_logger().info(f'{self.name}: end of bag ({self.frames} frames replayed, '
                               f'{self.replay_skipped} skipped as overdue)')

    def _publish(self, image, stamp) -> None:
        header = Header(stamp=stamp, frame_id=self.frame_id)
        self.image_pub.publish(intra_process.LocalImage(header, intra_process.readonly(image)))
        self.info_pub.publish(camera_info_msg(self.camera, header))
        self.frames += 1
        self.frame_rate.tick(time.monotonic())

    def _status(self, now: float) -> Status:
        """Frames published: ERROR when none for 0.5 s (a stopped sim or camera); WARN while
        frames are dropped (a renderer slower than the frame rate asked for)."""
        s = self.frame_rate.status(now)
        level, message = s.level, s.message.replace('events', 'frames published')
        dropping = self.drop_rate.rate_hz(now)
        if dropping:
            level = max(level, WARN)
            message += (f'; dropping {dropping:.1f} frames/s ({self.dropped} dropped in all): '
                        'the renderer cannot keep the frame rate')
        return Status(level, message, {**s.values, 'frames': self.frames,
                                       'frames_dropped': self.dropped,
                                       'backend': self.p['backend']})

    def _drop(self, count: int = 1) -> None:
        """Count frames the camera did not deliver (captures or triggers it was too late for)."""
        if count > 0:
            self.dropped += count
            self.drop_rate.tick(time.monotonic())

    def _late(self, stamp_ns: int, period_ns: int | None) -> bool:
        """Whether a capture at ``stamp_ns`` is more than a frame period behind the sim clock
        (its trigger or ticks queued while this camera rendered)."""
        return bool(self._sim_clock and period_ns and
                    self.get_clock().now().nanoseconds - stamp_ns > period_ns)

    def _on_scene_state(self, msg: PoseStamped) -> None:
        """Triggered: the plate state of each frame trigger is rendered; a trigger a frame
        period behind the clock is dropped, so a slow camera catches up with the newest."""
        stamp = stamp_to_ns(msg.header.stamp)
        self._drop(self.triggers.add(stamp))        # triggers that never reached this camera
        if self._late(stamp, self.triggers.period.period_ns):
            self._drop()
            return
        try:
            image = self.source.render(msg_to_pose(msg.pose))
        except ValueError as exc:
            self.get_logger().error(f'cannot render {self.name}: {exc}',
                                    throttle_duration_sec=5.0)
            return
        self._publish(image, msg.header.stamp)

    def _on_tick(self, msg: PoseStamped) -> None:
        """Free-running: the newest capture time the ticks now cover is rendered at the plate
        state interpolated there. Earlier ones the camera missed, and one more than a frame
        period behind the clock (ticks that queued while it rendered), are dropped, as a busy
        camera drops them: it never falls further behind."""
        stamp = stamp_to_ns(msg.header.stamp)
        if not self.scene.add(stamp, msg_to_pose(msg.pose)):
            self.free_run.reset()           # sim restart: time went back
        dropped = self.free_run.dropped
        due = self.free_run.due(stamp, self.scene.oldest_ns)
        if due is not None and self._late(due, self.free_run.period_ns):
            self.free_run.drop()
            due = None
        self._drop(self.free_run.dropped - dropped)
        if due is None:
            return
        pose = self.scene.at(due)
        if pose is None:
            return
        try:
            image = self.source.render(pose)
        except ValueError as exc:
            self.get_logger().error(f'cannot render {self.name}: {exc}',
                                    throttle_duration_sec=5.0)
            return
        self._publish(image, ns_to_stamp(due))

    def _on_timer(self) -> None:
        try:
            image = self.source.read()
            if image is None:
                return
            check_camera_matches(self.camera, image)
        except CameraSourceError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=5.0)
            return
        # v4l2: the driver's capture time on the node clock; file: the timer's time.
        stamp = getattr(self.source, 'last_stamp_ns', None)
        self._publish(image, ns_to_stamp(stamp) if stamp else self.get_clock().now().to_msg())

    def destroy_node(self):
        if getattr(self, '_replay_stop', None) is not None:
            self._replay_stop.set()
            self._replay_thread.join(timeout=2.0)
        self.source.close()
        return super().destroy_node()


def camera_name_from_args(argv) -> str | None:
    """The ``camera_name`` given with ``-p camera_name:=X`` (or ``--param``) on the command line:
    a standalone camera node is named after its camera, so that the ``/**/camera_b`` block of a
    params file applies to it."""
    argv = list(argv)
    for flag, value in zip(argv, argv[1:]):
        if flag in ('-p', '--param') and value.startswith('camera_name:='):
            return value.split(':=', 1)[1] or None
    return None


def main(args=None) -> int:
    argv = list(args if args is not None else sys.argv)
    name = camera_name_from_args(argv)
    return run_node(lambda: CameraNode(camera_name=name), SUMMARY, SPECS, argv)


if __name__ == '__main__':
    raise SystemExit(main())
