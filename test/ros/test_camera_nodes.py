"""Camera-publisher and sim nodes over real DDS (loopback only, this run's own domain)."""

import re
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.camera.model import save_camera_info
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.ros.camera import CameraNode
from stewart_vision.ros.conversions import image_to_msg, msg_to_image
from stewart_vision.ros.params import ParameterError
from stewart_vision.ros.qos import SENSOR_QOS
from stewart_vision.ros.sim import SimNode
from stewart_vision.geometry.platform import load_platform


def small_camera(ctx, name, ns='/stewart', **extra):
    """A 160x120 camera node; ``extra`` are parameters, ``file__path`` for ``file.path``."""
    params = [Parameter('camera_name', value=name), Parameter('width', value=160),
              Parameter('height', value=120)]
    params += [Parameter(k.replace('__', '.'), value=v) for k, v in extra.items()]
    return CameraNode(camera_name=name, namespace=ns, context=ctx, parameter_overrides=params)


def test_camera_publishes_images_at_the_sim_frame_rate(ros_context):
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('frame_rate_hz', value=20.0), Parameter('tick_rate_hz', value=200.0)])
    cam = small_camera(ros_context, 'camera_a')
    probe = cam.__class__.__mro__[1]('probe', context=ros_context)
    images, infos = [], []
    probe.create_subscription(Image, '/stewart/camera_a/image_raw',
                              lambda m: images.append((time.monotonic(), m)), SENSOR_QOS)
    probe.create_subscription(CameraInfo, '/stewart/camera_a/camera_info', infos.append,
                              SENSOR_QOS)
    spin = Spinner(ros_context, [sim, cam, probe])
    try:
        assert spin.wait_for(lambda: len(images) >= 5, 20.0), 'no images arrived'
        n0, t0 = len(images), time.monotonic()
        time.sleep(2.0)
        rate = (len(images) - n0) / (time.monotonic() - t0)
    finally:
        spin.stop()
    assert 14.0 <= rate <= 26.0, f'{rate:.1f} Hz, configured 20 Hz'
    msg = images[-1][1]
    assert (msg.width, msg.height, msg.encoding) == (160, 120, 'rgb8')
    assert msg.header.frame_id == 'camera_a_optical_frame'
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in images}
    info_stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in infos}
    assert len(stamps & info_stamps) >= 3     # camera_info shares the image's header
    k = np.array(infos[-1].k).reshape(3, 3)
    assert np.allclose(k, nominal_cameras(load_platform(), 160, 120)['camera_a'].k)
    img = msg_to_image(msg)
    assert img.shape == (120, 160, 3) and img[..., 1].max() > 150   # the green marker


def test_two_platforms_side_by_side_do_not_mix(ros_context):
    nodes = [SimNode(context=ros_context, namespace='/stewart'),
             SimNode(context=ros_context, namespace='/stewart_2', parameter_overrides=[
                 Parameter('mode', value='hold')])]
    probe = nodes[0].__class__.__mro__[1]('probe2', context=ros_context)
    seen = {'/stewart': [], '/stewart_2': []}
    for ns in seen:
        probe.create_subscription(PoseStamped, f'{ns}/ground_truth/pose',
                                  lambda m, n=ns: seen[n].append(m.pose.position.z), 10)
    spin = Spinner(ros_context, [*nodes, probe])
    try:
        assert spin.wait_for(lambda: len(seen['/stewart']) > 10 and
                             len(seen['/stewart_2']) > 10, 20.0)
    finally:
        spin.stop()
    # The demo platform moves, the held one stays at home height.
    assert np.ptp(seen['/stewart']) > 1e-4
    assert np.allclose(seen['/stewart_2'], 0.25, atol=2e-3)


def test_bad_parameters_are_refused_with_a_clear_message(ros_context):
    with pytest.raises(ParameterError, match='width'):
        small_camera(ros_context, 'camera_a', width=-5)
    with pytest.raises(ParameterError, match="backend = 'usb'"):
        small_camera(ros_context, 'camera_a', backend='usb')
    with pytest.raises(ValueError, match='camera_info_file'):
        small_camera(ros_context, 'camera_a', backend='file')
    with pytest.raises(ParameterError, match='mode'):
        SimNode(context=ros_context, parameter_overrides=[Parameter('mode', value='fly')])


def test_v4l2_backend_without_device_fails_with_one_clear_line(tmp_path):
    info = tmp_path / 'camera_a.yaml'
    save_camera_info(nominal_cameras(load_platform(), 160, 120)['camera_a'], str(info))
    proc = subprocess.run(
        [sys.executable, '-m', 'stewart_vision.ros.camera', '--ros-args',
         '-p', 'backend:=v4l2', '-p', 'v4l2.device:=/dev/video97', '-p',
         f'camera_info_file:={info}'], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    assert '/dev/video97 does not exist' in proc.stderr
    assert 'Traceback' not in proc.stderr + proc.stdout


@pytest.mark.parametrize('old,value,new', [
    ('bag_path', 'x', 'bag.path'), ('phase_s', 0.01, 'mujoco.phase_s'),
    ('file_path', 'x', 'file.path'), ('device', '/dev/video1', 'v4l2.device')])
def test_a_parameter_by_its_old_flat_name_is_refused_naming_the_new_one(ros_context, old, value,
                                                                        new):
    """Before the backends' parameters were scoped (``bag.path``), a params file with
    ``bag_path`` would now be ignored without a word: it is refused, with the new name."""
    with pytest.raises(ValueError, match=f'parameter {old} is now {re.escape(new)}') as err:
        small_camera(ros_context, 'camera_a', **{old: value})
    assert '\n' not in str(err.value)


def test_the_renamed_table_names_no_parameter_of_another_node():
    """An old name refused by the camera must not be one another node takes, or a pipeline's
    plain ``-p name:=`` for that node would stop the cameras (so jpeg_quality, the viewer's,
    is not refused)."""
    from stewart_vision.ros.camera_backends import RENAMED, SPECS
    from stewart_vision.ros.node_specs import all_specs
    others = {p.name for node, specs in all_specs().items() if node != 'camera_a'
              for p in specs}
    assert set(RENAMED) & others == set()
    assert set(RENAMED.values()) <= {p.name for p in SPECS}


def test_file_backend_replays_a_folder(ros_context, tmp_path):
    import cv2
    for i in range(3):
        img = np.full((120, 160, 3), 40 * i, np.uint8)
        cv2.imwrite(str(tmp_path / f'{i:03d}.png'), img)
    info = tmp_path / 'cam.yaml'
    save_camera_info(nominal_cameras(load_platform(), 160, 120)['camera_a'], str(info))
    cam = small_camera(ros_context, 'camera_a', backend='file', file__path=str(tmp_path),
                       camera_info_file=str(info), rate_hz=30.0, file__loop=True)
    probe = cam.__class__.__mro__[1]('probe3', context=ros_context)
    got = []
    probe.create_subscription(Image, '/stewart/camera_a/image_raw',
                              lambda m: got.append(int(msg_to_image(m)[0, 0, 0])), SENSOR_QOS)
    spin = Spinner(ros_context, [cam, probe])
    try:
        spin.wait_for(lambda: len(got) >= 8, 10.0)
    finally:
        spin.stop()
    # Frames in file order, looping: each next frame is the folder's next image.
    assert len(got) >= 8 and set(got) == {0, 40, 80}
    steps = [(b - a) % 120 for a, b in zip(got, got[1:])]
    assert steps.count(40) >= len(steps) - 1


def test_image_conversion_round_trip():
    from std_msgs.msg import Header
    img = np.random.default_rng(0).integers(0, 255, (7, 5, 3), dtype=np.uint8)
    msg = image_to_msg(img, Header())
    assert np.array_equal(msg_to_image(msg), img)
    msg.encoding = 'bgr8'
    assert np.array_equal(msg_to_image(msg), img[..., ::-1])
    msg.encoding = '16UC1'
    with pytest.raises(ValueError, match='not supported'):
        msg_to_image(msg)


def test_distorted_sim_camera_publishes_its_lens_in_camera_info(ros_context):
    d = [-0.2, 0.05, 0.0, 0.0, 0.0]
    sim = SimNode(context=ros_context)
    cam = small_camera(ros_context, 'camera_b', mujoco__distortion=d)
    probe = cam.__class__.__mro__[1]('probe4', context=ros_context)
    infos, images = [], []
    probe.create_subscription(CameraInfo, '/stewart/camera_b/camera_info', infos.append,
                              SENSOR_QOS)
    probe.create_subscription(Image, '/stewart/camera_b/image_raw', images.append, SENSOR_QOS)
    spin = Spinner(ros_context, [sim, cam, probe])
    try:
        assert spin.wait_for(lambda: len(images) >= 2 and infos, 30.0)
    finally:
        spin.stop()
    assert np.allclose(infos[-1].d, d)
    assert msg_to_image(images[-1]).shape == (120, 160, 3)


@pytest.mark.skipif(not __import__('glob').glob('/dev/video*'),
                    reason='no /dev/video* device on this machine')
def test_v4l2_backend_captures_from_a_present_device():
    from stewart_vision.camera.sources import V4l2Source
    device = sorted(__import__('glob').glob('/dev/video*'))[0]
    source = V4l2Source(device, 640, 480, 30.0)
    try:
        frame = source.read()
    finally:
        source.close()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
