"""The camera node's v4l2 backend as a user meets it, through the ROS graph: a CameraNode
in-process on a fake device (cv2.VideoCapture replaced by the fake's, the device a real
path), its images on image_raw and its state on /diagnostics."""

import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from fake_v4l2 import MJPG, YUYV, FakeDevice
from ros_helpers import Spinner
from stewart_vision.camera.model import save_camera_info
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.camera import CameraNode
from stewart_vision.ros.qos import SENSOR_QOS

OK, WARN, ERROR = 0, 1, 2
MANUAL = {'exposure_auto': 'manual', 'exposure_time_us': 10000, 'focus_auto': 'manual',
          'focus_absolute': 30, 'gain': 12}


class Graph:
    """A v4l2 camera_a on ``device`` and a probe hearing its images and diagnostics."""

    def __init__(self, ctx, tmp_path, monkeypatch, device, **params):
        monkeypatch.setattr(cv2, 'VideoCapture', device.open)
        path = tmp_path / 'video0'          # the device node the user names
        path.touch()
        info = tmp_path / 'camera_a.yaml'
        save_camera_info(nominal_cameras(load_platform(), 160, 120)['camera_a'], str(info))
        overrides = [Parameter('camera_name', value='camera_a'), Parameter('width', value=160),
                     Parameter('height', value=120), Parameter('backend', value='v4l2'),
                     Parameter('rate_hz', value=30.0), Parameter('v4l2.device', value=str(path)),
                     Parameter('camera_info_file', value=str(info))]
        overrides += [Parameter(f'v4l2.{k}', value=v) for k, v in params.items()]
        self.cam = CameraNode(camera_name='camera_a', context=ctx,
                              parameter_overrides=overrides)
        self.probe = Node('probe_v4l2', context=ctx)
        self.images, self.statuses = [], []
        self.probe.create_subscription(Image, '/stewart/camera_a/image_raw',
                                       lambda m: self.images.append(time.monotonic()),
                                       SENSOR_QOS)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 10)
        self.spin = Spinner(ctx, [self.cam, self.probe])

    def _diagnostics(self, msg):
        for s in msg.status:
            if s.name == 'camera_a: camera_a':
                self.statuses.append((time.monotonic(), s.level[0], s.message,
                                      {kv.key: kv.value for kv in s.values}))

    def first_status(self, after, level):
        return next((s for s in self.statuses if s[0] > after and s[1] == level), None)


def test_an_unplug_is_an_error_within_a_second_and_a_replug_resumes_by_itself(
        ros_context, tmp_path, monkeypatch):
    device = FakeDevice(fps=30.0, formats=(YUYV,))
    g = Graph(ros_context, tmp_path, monkeypatch, device, **MANUAL)
    try:
        assert g.spin.wait_for(lambda: len(g.images) >= 10 and g.first_status(0, OK), 10.0)
        ok = g.first_status(0, OK)
        assert ok[3]['exposure_auto'] == 'manual (1)' and ok[3]['gain'] == '12'
        assert ok[3]['pixel_format'] == 'YUYV'

        device.unplug()
        unplugged = time.monotonic()
        assert g.spin.wait_for(lambda: g.first_status(unplugged, ERROR), 2.0)
        error = g.first_status(unplugged, ERROR)
        assert error[0] - unplugged < 1.0, error
        time.sleep(1.2)                        # unplugged a while: the node retries, and lives
        assert g.spin.errors == [] and g.cam.context.ok()
        assert g.statuses[-1][0] > time.monotonic() - 0.6       # diagnostics keep coming
        assert g.statuses[-1][1] == ERROR and 'device lost' in g.statuses[-1][2]
        assert len(device.captures) >= 2 and not device.captures[-1].isOpened()

        device.replug()
        replugged = time.monotonic()
        assert g.spin.wait_for(lambda: sum(t > replugged for t in g.images) >= 10, 10.0), \
            'frames did not resume after the replug'
        back = device.captures[-1]
        assert back.isOpened()
        assert back.controls[cv2.CAP_PROP_AUTO_EXPOSURE] == 1      # re-applied
        assert back.controls[cv2.CAP_PROP_EXPOSURE] == 100 and \
            back.controls[cv2.CAP_PROP_GAIN] == 12
        assert g.spin.wait_for(lambda: g.first_status(replugged, OK), 3.0)
        assert g.first_status(replugged, OK)[3]['reconnects'] == '1'
    finally:
        g.spin.stop()


def test_a_missing_control_and_auto_exposure_are_warnings_naming_them(
        ros_context, tmp_path, monkeypatch):
    device = FakeDevice(formats=(YUYV,), controls={cv2.CAP_PROP_AUTO_EXPOSURE: 3,
                                                   cv2.CAP_PROP_EXPOSURE: 100})
    g = Graph(ros_context, tmp_path, monkeypatch, device, gain=12, focus_auto='manual')
    try:
        assert g.spin.wait_for(lambda: len(g.images) >= 5 and g.first_status(0, WARN), 10.0)
        warn = g.first_status(0, WARN)
        assert 'v4l2.gain: the device has no such control (CAP_PROP_GAIN)' in warn[2]
        assert 'v4l2.focus_auto: the device has no such control' in warn[2]
        assert 'exposure_auto is auto' in warn[2]
        assert warn[3]['gain'] == 'n/a' and warn[3]['exposure_auto'] == 'auto (3)'
    finally:
        g.spin.stop()


def test_an_mjpeg_stream_shows_its_jpeg_quality_for_the_detector(
        ros_context, tmp_path, monkeypatch):
    # the fake device's JPEGs are OpenCV's at quality 100; the node reads it from the DQT
    g = Graph(ros_context, tmp_path, monkeypatch, FakeDevice(formats=(MJPG,)),
              pixel_format='mjpeg', **MANUAL)
    try:
        assert g.spin.wait_for(lambda: any(s[3].get('jpeg_quality') for s in g.statuses),
                               10.0), g.statuses[-1:]
        values = next(s[3] for s in g.statuses if s[3].get('jpeg_quality'))
        assert values['jpeg_quality'] == '100'
        assert g.cam.backend.jpeg_quality == 100
    finally:
        g.spin.stop()
