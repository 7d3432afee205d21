"""Camera-publisher node: one per camera (camera_a, camera_b, camera_c).

Publishes ``<camera>/image_raw`` (sensor_msgs/Image, rgb8) and ``<camera>/camera_info``
(sensor_msgs/CameraInfo) with one header: the stamp of the scene state the image shows and
frame_id ``frame_id`` (default ``<camera>_optical_frame``); ``<camera>/image_raw/compressed``
(sensor_msgs/CompressedImage, JPEG as image_transport's compressed plugin writes it, the same
header), encoded only while someone subscribes to it; and ``<camera>/camera_pose``
(geometry_msgs/PoseStamped, latched: T_base_optical in base_link, when known).

Calibration (backends v4l2, file, bag), as camera_info_manager does it
(stewart_vision.camera.info_manager): ``camera_info_url`` (``file:///...yaml``,
``package://<pkg>/...yaml``; empty: ``~/.ros/camera_info/<camera_name>.yaml`` when it exists),
else ``camera_info_file``; the service ``<camera>/set_camera_info`` (sensor_msgs/SetCameraInfo)
saves a new calibration where the URL points and applies it to the next camera_info.

Backends (``backend``; one module each in ``stewart_vision.ros.camera_backends``, picked from
its table, each with its own parameters ``<backend>.<name>``): ``mujoco`` renders the simulated
platform, at the sim's frame trigger (``mujoco.trigger: sync``: the three cameras share stamps)
or at its own capture times on sim time (``free_running``), as a webcam would; ``v4l2`` reads
a real camera, ``file`` replays a folder of images or a video, ``bag`` replays this camera's
images and camera_info (and its camera_pose) from a bag written by ``record``, re-stamped onto
this node's clock (stewart_vision.recording.replay: recorded order and timing,
``bag.replay_rate``). The parameters shared by the backends are flat.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CompressedImage
from sensor_msgs.srv import SetCameraInfo
from std_msgs.msg import Header

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.monitoring.status import WARN, FrequencyStatus, Status, worst
from stewart_vision.ros.camera_backends import BACKENDS, RENAMED, SPECS as BACKEND_SPECS
from stewart_vision.camera import info_manager
from stewart_vision.ros.conversions import camera_info_msg, encode_compressed, pose_to_msg
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.intra_process import readonly
from stewart_vision.ros.params import declare_parameters, refuse_renamed
from stewart_vision.ros.qos import LATCHED_QOS, QOS_CHOICES, image_qos
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param, check_camera_names
from stewart_vision.geometry.platform import load_platform

SPECS = (
    Param('camera_name', 'camera_a', 'Camera name: topics are <camera_name>/image_raw etc.'),
    Param('backend', 'mujoco', 'Image source (its parameters are <backend>.<name>)',
          choices=tuple(BACKENDS)),
    Param('width', 640, 'Image width', min_value=16, max_value=8192, unit='px'),
    Param('height', 480, 'Image height', min_value=12, max_value=8192, unit='px'),
    Param('rate_hz', 10.0, 'Frame rate of the v4l2 and file backends and of a free-running '
          'mujoco camera (a triggered one follows the sim\'s frame_rate_hz)', min_value=0.1,
          max_value=240.0, unit='Hz'),
    Param('qos', 'sensor_data', 'QoS of image_raw and camera_info', choices=QOS_CHOICES),
    PLATFORM_FILE,
    Param('frame_id', '', 'frame_id of image_raw and camera_info; empty: '
          '<camera_name>_optical_frame'),
    Param('camera_info_url', '', 'v4l2/file/bag: where the calibration is read and '
          'set_camera_info saves it (camera_info_manager): file:///path.yaml, '
          'package://<pkg>/path.yaml; empty: ~/.ros/camera_info/<camera_name>.yaml if it '
          'exists, else camera_info_file'),
    Param('camera_info_file', '', 'v4l2/file/bag: camera_calibration_parsers YAML used when '
          'camera_info_url names no file (v4l2, file: one of them is required; bag: it and '
          'an explicit camera_info_url override the recorded camera_info)'),
    Param('compressed.jpeg_quality', 80, 'JPEG quality of image_raw/compressed (encoded only '
          'while it has a subscriber)', min_value=1, max_value=100),
    Param('extrinsics_file', '', 'v4l2/file/bag: YAML with this camera\'s pose in the base '
          'frame (calibrate_extrinsics); empty: no camera_pose (bag: the recorded one)'),
) + BACKEND_SPECS
SUMMARY = ('camera: publishes one camera\'s images and camera_info (mujoco, v4l2, file or '
           'bag).')


class CameraNode(BaseNode):
    def __init__(self, **kwargs):
        namespace = kwargs.pop('namespace', '/stewart')
        probe = kwargs.pop('camera_name', None)
        super().__init__(probe or 'camera', namespace=namespace, **kwargs)
        refuse_renamed(self, RENAMED)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.name = check_camera_names([self.p['camera_name']], self.platform)[0]
        self.frame_id = self.p['frame_id'] or f'{self.name}_optical_frame'
        qos = image_qos(self.p['qos'])
        self.calibration_url = info_manager.resolve_url(    # a malformed URL: exit 2
            self.p['camera_info_url'], self.name, _package_share)
        self.camera_overridden = False      # bag: node's own lens, not the recorded one
        # Before image_raw: a recorder deciding between the two sees this one first.
        self.compressed_pub = self.create_publisher(
            CompressedImage, f'{self.name}/image_raw/compressed', qos)
        self.compressed_encoded = self.compressed_passed = 0
        # In-process the frame's array itself (no serialising); camera_info too (the viewer
        # polls it).
        self.image_pub = topics.publisher(self, topics.FRAME, f'{self.name}/image_raw', qos)
        self.info_pub = topics.publisher(self, topics.CAMERA_INFO, f'{self.name}/camera_info',
                                         qos)
        self.pose_pub = self.create_publisher(PoseStamped, f'{self.name}/camera_pose',
                                              LATCHED_QOS)
        self.frames = self.dropped = 0
        self.frame_rate = FrequencyStatus(None)
        self.drop_rate = FrequencyStatus(None)      # frames dropped per second
        self._sim_clock = bool(self.get_parameter('use_sim_time').value)
        self.diagnostics = Updater(self)
        self.diagnostics.add(self.name, self._status)
        backend = self.p['backend']
        self.backend = BACKENDS[backend](self)
        self.source, self.camera = self.backend.source, self.backend.camera
        self.create_service(SetCameraInfo, f'{self.name}/set_camera_info',
                            self._on_set_camera_info)
        if self.camera.pose is not None:
            msg = PoseStamped()
            msg.header.frame_id = 'base_link'
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.pose = pose_to_msg(self.camera.pose)
            self.pose_pub.publish(msg)
        self.get_logger().info(f'{self.name}: {backend} {self.camera.width}x'
                               f'{self.camera.height}')

    def publish(self, image, stamp, jpeg: bytes | None = None) -> None:
        """Publish a frame the backend made (an RGB array) with its camera_info, at ``stamp``,
        and on image_raw/compressed when subscribed: ``jpeg`` (a device's own JPEG of this
        frame, e.g. an MJPEG camera's buffer) as it is, else the image encoded here."""
        header = Header(stamp=stamp, frame_id=self.frame_id)
        self.image_pub.publish(topics.Frame(header, readonly(image)))
        self.info_pub.publish(camera_info_msg(self.camera, header))
        self.publish_compressed(header, image, jpeg)
        self.frames += 1
        self.frame_rate.tick(time.monotonic())

    def publish_compressed(self, header, image=None, jpeg: bytes | None = None) -> bool:
        """``<camera>/image_raw/compressed`` for the frame of ``header``, only while someone
        subscribes (else nothing is encoded): ``jpeg`` passed through unchanged (the hook for
        a backend whose device delivers JPEG), else ``image`` (RGB array) encoded at
        ``compressed.jpeg_quality``. Whether it published."""
        if not self.compressed_pub.get_subscription_count():
            return False
        if jpeg is not None:
            msg = CompressedImage(header=header, format='rgb8; jpeg compressed bgr8',
                                  data=bytes(jpeg))
            self.compressed_passed += 1
        else:
            try:
                msg = encode_compressed(image, header, 'jpeg',
                                        self.p['compressed.jpeg_quality'])
            except ValueError as exc:
                self.get_logger().error(f'{self.name}: image_raw/compressed: {exc}',
                                        throttle_duration_sec=5.0)
                return False
            self.compressed_encoded += 1
        self.compressed_pub.publish(msg)
        return True

    def calibration(self):
        """The calibration this camera starts with (camera_info_url's file, else
        camera_info_file) and where it came from ('url', 'default', 'file'; (None, '') when
        neither names one); ValueError for a file that is not a calibration."""
        return info_manager.load_calibration(self.calibration_url, self.name,
                                             self.p['camera_info_file'])

    def _on_set_camera_info(self, request, response):
        """sensor_msgs/SetCameraInfo: check, save where camera_info_url points, then apply (the
        next camera_info carries it). A refused or unsaved calibration changes nothing."""
        response.success, response.status_message = self._set_camera_info(request.camera_info)
        line = f'{self.name}: set_camera_info: {response.status_message}'
        if response.success:
            self.get_logger().info(line)
        else:
            self.get_logger().warn(line)
        return response

    def _set_camera_info(self, info) -> tuple[bool, str]:
        if self.p['backend'] == 'mujoco':
            return False, 'a mujoco camera\'s lens is the simulation\'s (mujoco.distortion)'
        current = self.camera
        problem = info_manager.new_calibration_problem(info.width, info.height, info.k,
                                                       info.d, info.distortion_model, current)
        if problem:
            return False, f'refused, lens kept: {problem}'
        camera = info_manager.calibration_from_fields(current, info.k, info.d)
        problem = info_manager.save_calibration(self.calibration_url, camera)
        if problem:
            return False, f'not saved, lens kept: {problem}'
        self.camera = self.backend.camera = camera
        self.camera_overridden = True
        return True, f'saved to {self.calibration_url.path} and applied'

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
        status = Status(level, message, {**s.values, 'frames': self.frames,
                                         'frames_dropped': self.dropped,
                                         'compressed_encoded': self.compressed_encoded,
                                         'compressed_passed': self.compressed_passed,
                                         'backend': self.p['backend']})
        device = getattr(getattr(self, 'backend', None), 'status', None)   # v4l2: the device
        return worst([status, device(now)]) if device else status

    def drop(self, count: int = 1) -> None:
        """Count frames the camera did not deliver (captures or triggers it was too late for)."""
        if count > 0:
            self.dropped += count
            self.drop_rate.tick(time.monotonic())

    def late(self, stamp_ns: int, period_ns: int | None) -> bool:
        """Whether a capture at ``stamp_ns`` is more than a frame period behind the sim clock
        (its trigger or ticks queued while this camera rendered)."""
        return bool(self._sim_clock and period_ns and
                    self.get_clock().now().nanoseconds - stamp_ns > period_ns)

    def destroy_node(self):
        if getattr(self, 'backend', None) is not None:
            self.backend.close()
        return super().destroy_node()


def _package_share(package: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    return get_package_share_directory(package)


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
