"""camera_info_manager's conventions on the camera node through the ROS graph (file backend,
real DDS on loopback, HOME pointed at a tmp folder): a client calls
``<camera>/set_camera_info``, the YAML lands where camera_info_url points and the next
camera_info carries the new K; a refused calibration leaves K as it was; ``frame_id`` is a
parameter of its own; a malformed URL stops the node with one line."""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo
from sensor_msgs.srv import SetCameraInfo

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.camera.model import load_camera_info, save_camera_info
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.detection.synthetic import render_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.camera import CameraNode
from stewart_vision.ros.qos import SENSOR_QOS

W, H = 160, 120


@pytest.fixture
def home(tmp_path, monkeypatch):
    """HOME in a tmp folder (the default URL's ~/.ros/camera_info/ is written there)."""
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    monkeypatch.delenv('ROS_HOME', raising=False)
    return tmp_path / 'home'


def frames_folder(tmp_path):
    import cv2
    folder = tmp_path / 'frames'
    folder.mkdir(exist_ok=True)
    img = render_marker(W, H, [[40, 30], [110, 35], [105, 90], [45, 85]])
    cv2.imwrite(str(folder / '000.png'), img[..., ::-1])
    info = tmp_path / 'nominal.yaml'
    save_camera_info(nominal_cameras(load_platform(), W, H)['camera_a'], str(info))
    return folder, info


def camera(ctx, tmp_path, **extra):
    folder, info = frames_folder(tmp_path)
    params = dict(camera_name='camera_a', width=W, height=H, backend='file', rate_hz=20.0,
                  camera_info_file=str(info), **{'file.path': str(folder)})
    params.update(extra)
    return CameraNode(camera_name='camera_a', context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


class Client(Node):
    def __init__(self, ctx):
        super().__init__('calibrator', context=ctx)
        self.infos = []
        self.create_subscription(CameraInfo, '/stewart/camera_a/camera_info', self.infos.append,
                                 SENSOR_QOS)
        self.client = self.create_client(SetCameraInfo, '/stewart/camera_a/set_camera_info')

    def call(self, spin, info: CameraInfo):
        assert spin.wait_for(lambda: self.client.service_is_ready(), 10.0), 'no service'
        future = self.client.call_async(SetCameraInfo.Request(camera_info=info))
        assert spin.wait_for(future.done, 10.0), 'no answer'
        return future.result()

    def next_k(self, spin):
        """K of a camera_info published after now."""
        n = len(self.infos)
        assert spin.wait_for(lambda: len(self.infos) > n + 1, 10.0)
        return np.reshape(self.infos[-1].k, (3, 3))


def calibration(fx, width=W, height=H, d=(-0.05, 0.01, 0.0, 0.0, 0.0)):
    msg = CameraInfo(width=width, height=height, distortion_model='plumb_bob', d=list(d))
    msg.k = [fx, 0.0, 80.5, 0.0, fx + 1.0, 60.5, 0.0, 0.0, 1.0]
    return msg


def test_set_camera_info_saves_to_the_default_url_applies_at_once_and_refuses_bad_lenses(
        ros_context, tmp_path, home):
    cam = camera(ros_context, tmp_path)
    nominal_k = cam.camera.k.copy()
    client = Client(ros_context)
    spin = Spinner(ros_context, [cam, client])
    saved = home / '.ros' / 'camera_info' / 'camera_a.yaml'
    try:
        assert np.allclose(client.next_k(spin), nominal_k)
        assert not saved.parent.exists()
        answer = client.call(spin, calibration(210.0))
        assert answer.success, answer.status_message
        assert str(saved) in answer.status_message
        k = client.next_k(spin)
        assert (k[0, 0], k[1, 1], k[0, 2], k[1, 2]) == (210.0, 211.0, 80.5, 60.5)
        assert np.allclose(client.infos[-1].d, [-0.05, 0.01, 0, 0, 0])
        written = load_camera_info(str(saved))
        assert np.array_equal(written.k, k) and (written.width, written.height) == (W, H)
        assert yaml.safe_load(saved.read_text())['camera_name'] == 'camera_a'

        for bad, says in ((calibration(float('nan')), 'finite'),
                          (calibration(-5.0), 'fx, fy > 0'),
                          (calibration(200.0, width=320, height=240), 'not the image size'),
                          (calibration(200.0, d=(0.1, 0.2)), '0, 4, 5 or 8')):
            answer = client.call(spin, bad)
            assert not answer.success and says in answer.status_message, answer.status_message
            assert np.array_equal(client.next_k(spin), k)    # the lens in use is kept
            assert np.array_equal(load_camera_info(str(saved)).k, k)
    finally:
        spin.stop()
        cam.destroy_node()
    # A camera started now finds the saved calibration at the default URL, before
    # camera_info_file.
    again = camera(ros_context, tmp_path)
    try:
        assert again.camera.k[0, 0] == 210.0
    finally:
        again.destroy_node()


def test_set_camera_info_says_why_it_cannot_write_and_keeps_the_lens(
        ros_context, tmp_path, home, monkeypatch):
    # A package:// URL (a package installed under a tmp prefix, found by ament_index_python).
    prefix = tmp_path / 'prefix'
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'stewart_vision'
     ).write_text('')
    (prefix / 'share' / 'stewart_vision' / 'config').mkdir(parents=True)
    shipped = prefix / 'share' / 'stewart_vision' / 'config' / 'camera_a.yaml'
    save_camera_info(nominal_cameras(load_platform(), W, H)['camera_a'], str(shipped))
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    (tmp_path / 'plain_file').write_text('not a folder')
    for url, says in (('package://stewart_vision/config/camera_a.yaml', 'read-only'),
                      (f'file://{tmp_path}/plain_file/camera_a.yaml', 'cannot write')):
        cam = camera(ros_context, tmp_path, camera_info_url=url)
        client = Client(ros_context)
        spin = Spinner(ros_context, [cam, client])
        try:
            before = client.next_k(spin)
            answer = client.call(spin, calibration(210.0))
            assert not answer.success and says in answer.status_message, answer.status_message
            assert np.array_equal(client.next_k(spin), before)
        finally:
            spin.stop()
            cam.destroy_node()
            client.destroy_node()
    assert not (home / '.ros').exists()


def test_frame_id_is_a_parameter_of_its_own(ros_context, tmp_path, home):
    cam = camera(ros_context, tmp_path, frame_id='lens_a')
    client = Client(ros_context)
    spin = Spinner(ros_context, [cam, client])
    try:
        client.next_k(spin)
    finally:
        spin.stop()
    assert client.infos[-1].header.frame_id == 'lens_a'


@pytest.mark.parametrize('url', ['http://host/camera_a.yaml', 'file://relative.yaml',
                                 'package://no_such_package_xyz/a.yaml'])
def test_a_malformed_camera_info_url_is_one_line_at_start(tmp_path, url):
    folder, info = frames_folder(tmp_path)
    env = dict(os.environ, HOME=str(tmp_path))
    proc = subprocess.run(
        [sys.executable, '-m', 'stewart_vision.ros.camera', '--ros-args', '-p',
         'backend:=file', '-p', f'file.path:={folder}', '-p', f'camera_info_file:={info}',
         '-p', f'camera_info_url:={url}'],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'camera_info_url' in proc.stderr and 'Traceback' not in proc.stderr + proc.stdout
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
