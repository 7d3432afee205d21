"""A bag from another camera driver (usb_cam's topic names, compressed images only, no
camera_info, no camera_pose), written by an independent writer (the rosbags library's Writer
with rclpy-serialised messages and OpenCV's JPEG, not the package's recording code), from
frames the project's MuJoCo scene rendered along the demo trajectory: replayed by ``pipeline
--no-sim`` with a params file as a user would write it (backend bag, bag.topic, each camera's
camera_info_file and an extrinsics file), the leg lengths are the truth the bag holds."""

import os
import re
import signal
import subprocess

import cv2
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import Header

from repo_paths import ROOT
from ros_helpers import module, stamp_ns
from stewart_vision.camera.model import extrinsics_to_yaml, save_camera_info
from stewart_vision.geometry.platform import load_platform
from stewart_vision.recording.replay import ReplayTimeline
from stewart_vision.ros.conversions import ns_to_stamp
from stewart_vision.sim.simulation import PlatformSimulation, demo_pose

CAMERAS = load_platform().cameras.names
W, H = 320, 240
SETS = 30                       # 3 s at 10 Hz
PERIOD_NS = 100_000_000
T0_NS = 1_700_000_000_000_000_000
TRUTH = '/usb_rig/truth/leg_lengths'
# JPEG quality 90 at 320x240, as test_bags' compressed replay (measured there: RMS 0.044 mm).
RMS_MM, MAX_MM = 0.1, 0.3


def driver_topic(cam):
    return f'/usb_cam_{cam[-1]}/image_raw/compressed'


@pytest.fixture(scope='module')
def foreign_bag(tmp_path_factory):
    """The bag, and the calibration files a user of those cameras has."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = tmp_path_factory.mktemp('foreign')
    bag = folder / 'usb_cam_session'
    platform = load_platform()
    truth = {}
    with PlatformSimulation(platform, W, H) as sim, \
            Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        images = {c: writer.add_connection(driver_topic(c), 'sensor_msgs/msg/CompressedImage',
                                           typestore=store) for c in CAMERAS}
        legs = writer.add_connection(TRUTH, 'sensor_msgs/msg/JointState', typestore=store)
        models = sim.cameras()
        for k in range(SETS):
            sim.set_pose(demo_pose(platform, 0.1 * k))
            stamp = T0_NS + k * PERIOD_NS
            header = Header(stamp=ns_to_stamp(stamp))
            for cam in CAMERAS:
                ok, jpeg = cv2.imencode('.jpg', sim.render(cam)[..., ::-1],
                                        [cv2.IMWRITE_JPEG_QUALITY, 90])
                assert ok
                header.frame_id = f'usb_cam_{cam[-1]}'
                msg = CompressedImage(header=header, format='jpeg', data=jpeg.tobytes())
                writer.write(images[cam], stamp + 1_000_000, serialize_message(msg))
            truth[stamp] = np.array(sim.leg_extensions())
            writer.write(legs, stamp + 2_000_000, serialize_message(JointState(
                header=Header(stamp=ns_to_stamp(stamp), frame_id='base_link'),
                position=[float(v) for v in truth[stamp]])))
    infos = {}
    for cam in CAMERAS:
        infos[cam] = folder / f'{cam}.yaml'
        save_camera_info(models[cam], str(infos[cam]))
    extrinsics = folder / 'extrinsics.yaml'
    extrinsics.write_text(extrinsics_to_yaml({c: m.pose for c, m in models.items()}))
    return bag, infos, extrinsics


def replay_params(path, bag, infos, extrinsics):
    doc = {'/**': {'ros__parameters': {'backend': 'bag', 'bag': {'path': str(bag)},
                                       'extrinsics_file': str(extrinsics)}}}
    for cam in CAMERAS:
        # replay_delay_s 4: the recorder, started beside the pipeline, is listening by then.
        doc[f'/**/{cam}'] = {'ros__parameters': {'bag': {'topic': driver_topic(cam),
                                                         'replay_delay_s': 4.0},
                                                 'camera_info_file': str(infos[cam])}}
    path.write_text(yaml.safe_dump(doc))
    return path


def test_another_drivers_compressed_bag_replays_to_its_truth(foreign_bag, tmp_path):
    bag, infos, extrinsics = foreign_bag
    params = replay_params(tmp_path / 'replay.yaml', bag, infos, extrinsics)
    # No ~/.ros/camera_info of the user's; the detector kernels' cache where it was.
    env = dict(os.environ, HOME=str(tmp_path), XDG_CACHE_HOME=os.environ.get(
        'XDG_CACHE_HOME', os.path.expanduser('~/.cache')))
    replayed = tmp_path / 'replayed'
    rec = subprocess.Popen(module('record', '--output', str(replayed), '--quiet',
                                  'leg_lengths'), cwd=ROOT, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        pipe = subprocess.run(module('pipeline', '--no-sim', '--quiet', '--duration',
                                     str(SETS * PERIOD_NS / 1e9 + 10.0), '--ros-args',
                                     '--params-file', str(params)),
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
        assert pipe.returncode == 0, pipe.stderr[-2000:]
    finally:
        rec.send_signal(signal.SIGTERM)
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err[-2000:]
    for cam in CAMERAS:
        assert f'{SETS} frames of {driver_topic(cam)}' in pipe.stderr, pipe.stderr[-2000:]
    logged = set(re.findall(r'recorded stamp (\d+) ns -> (\d+) ns', pipe.stderr))
    assert len(logged) == 1, pipe.stderr[-2000:]
    origin, start = (int(v) for v in logged.pop())
    assert origin == T0_NS
    timeline = ReplayTimeline(origin, start)
    with open(next(replayed.glob('*.mcap')), 'rb') as f:
        msgs = [deserialize_message(m.data, JointState) for _, _, m in
                make_reader(f).iter_messages(topics=['/stewart/leg_lengths'])]
    with open(next(bag.glob('*.mcap')), 'rb') as f:       # the truth as the bag holds it
        truth = {stamp_ns(m.header): np.array(m.position) for m in (
            deserialize_message(x.data, JointState) for _, _, x in
            make_reader(f).iter_messages(topics=[TRUTH]))}
    assert len(truth) == SETS
    legs = {timeline.recorded_ns(stamp_ns(m.header)): np.array(m.position) for m in msgs}
    assert set(legs) <= set(truth), sorted(set(legs) - set(truth))[:3]   # stamps of the images
    assert len(legs) >= 0.8 * SETS, (len(legs), [
        line for line in pipe.stderr.splitlines() if 'WARN' in line or 'ERROR' in line][-8:])
    errors = np.array([legs[s] - truth[s] for s in legs])
    rms_mm = 1e3 * float(np.sqrt(np.mean(errors ** 2)))
    max_mm = 1e3 * float(np.abs(errors).max())
    print(f'foreign bag replay: {len(legs)} legs, RMS {rms_mm:.4f} mm, max {max_mm:.4f} mm')
    assert rms_mm <= RMS_MM and max_mm <= MAX_MM, (rms_mm, max_mm)


@pytest.mark.parametrize('extra, says', [
    (['-p', 'bag.topic:=/camera1/image_raw'],
     'has no image topic /camera1/image_raw (its image topics: '
     '/usb_cam_a/image_raw/compressed, /usb_cam_b/image_raw/compressed, '
     '/usb_cam_c/image_raw/compressed)'),
    (['-p', 'bag.topic:=/usb_cam_a/image_raw/compressed', '-p',
      'bag.camera_info_topic:=/usb_cam_a/camera_info'],
     'has no camera_info topic /usb_cam_a/camera_info (its camera_info topics: none)'),
    (['-p', 'bag.topic:=/usb_cam_a/image_raw/compressed'],
     'has no camera_info for /usb_cam_a/image_raw/compressed: set camera_info_file'),
])
def test_a_topic_the_bag_lacks_is_one_line_naming_the_bags_topics(
        foreign_bag, tmp_path, extra, says):
    bag, _, _ = foreign_bag
    cam = subprocess.run(module('camera', '--ros-args', '-p', 'backend:=bag',
                                '-p', f'bag.path:={bag}', *extra),
                         cwd=ROOT, env=dict(os.environ, HOME=str(tmp_path)),
                         capture_output=True, text=True, timeout=60)
    assert cam.returncode == 2, cam.stderr
    assert says in cam.stderr and 'Traceback' not in cam.stderr + cam.stdout, cam.stderr
    assert len(cam.stderr.strip().splitlines()) == 1, cam.stderr
