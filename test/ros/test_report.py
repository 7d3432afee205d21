"""``report`` on a bag recorded here: a short session of the simulated pipeline at 320x240,
written as a rosbag2 MCAP bag (CDR) from what an independent subscriber receives."""

import time
from types import SimpleNamespace

import matplotlib.image
import numpy as np
import pytest

from stewart_vision.viz.report import DPI, HEIGHT_IN, PLOTS, WIDTH_IN

CAMERAS = ('camera_a', 'camera_b', 'camera_c')
# topic (in /stewart unless absolute) -> rosbags message type
TOPICS = {'leg_lengths': 'sensor_msgs/msg/JointState',
          'ground_truth/leg_lengths': 'sensor_msgs/msg/JointState',
          'pose': 'geometry_msgs/msg/PoseStamped',
          'ground_truth/pose': 'geometry_msgs/msg/PoseStamped',
          '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
          **{f'{c}/marker': 'geometry_msgs/msg/PolygonStamped' for c in CAMERAS},
          **{f'{c}/camera_info': 'sensor_msgs/msg/CameraInfo' for c in CAMERAS}}


def record_session(bag_dir, seconds_running=5.0, seconds_without_camera_c=4.0):
    """Run the simulated pipeline in-process and record it; camera_c is stopped for the last
    ``seconds_without_camera_c`` so that the bag holds sets that were not fused."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from ros_helpers import Spinner
    from stewart_vision.ros.pipeline import build_nodes
    from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
    import diagnostic_msgs.msg
    import geometry_msgs.msg
    import sensor_msgs.msg

    classes = {'sensor_msgs/msg/JointState': sensor_msgs.msg.JointState,
               'sensor_msgs/msg/CameraInfo': sensor_msgs.msg.CameraInfo,
               'geometry_msgs/msg/PoseStamped': geometry_msgs.msg.PoseStamped,
               'geometry_msgs/msg/PolygonStamped': geometry_msgs.msg.PolygonStamped,
               'diagnostic_msgs/msg/DiagnosticArray': diagnostic_msgs.msg.DiagnosticArray}
    typestore = get_typestore(Stores.ROS2_JAZZY)
    ctx = Context()
    rclpy.init(context=ctx)
    writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    counts = {}
    try:
        nodes = build_nodes(SimpleNamespace(no_sim=False, closed_loop=False, quiet=True),
                            context=ctx, overrides=[Parameter('width', value=320),
                                                    Parameter('height', value=240)])
        recorder = Node('recorder', context=ctx)
        for rel, msgtype in TOPICS.items():
            topic = rel if rel.startswith('/') else f'/stewart/{rel}'
            conn = writer.add_connection(topic, msgtype, typestore=typestore)
            qos = SENSOR_QOS if rel.endswith('camera_info') else (
                10 if rel == '/diagnostics' else RESULT_QOS)

            def write(msg, conn=conn, topic=topic):
                writer.write(conn, time.time_ns(), serialize_message(msg))
                counts[topic] = counts.get(topic, 0) + 1
            recorder.create_subscription(classes[msgtype], topic, write, qos)
        spin = Spinner(ctx, [*nodes, recorder])
        try:
            assert spin.wait_for(lambda: counts.get('/stewart/leg_lengths', 0) >= 3, 90.0)
            time.sleep(seconds_running)
            camera_c = next(n for n in nodes if n.get_name() == 'camera_c')
            assert spin.stop_node(spin.nodes.index(camera_c))
            time.sleep(seconds_without_camera_c)
        finally:
            spin.stop()
    finally:
        writer.close()
        rclpy.try_shutdown(context=ctx)
    return counts


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('session') / 'bag'
    counts = record_session(str(path))
    assert counts['/stewart/leg_lengths'] >= 20, counts
    return str(path), counts


def test_the_session_reads_back_as_recorded(bag):
    from stewart_vision.viz.session import load_session
    path, counts = bag
    s = load_session(path)
    assert len(s.legs) == counts['/stewart/leg_lengths']
    assert len(s.truth_legs) == counts['/stewart/ground_truth/leg_lengths']
    assert set(s.markers) == set(CAMERAS)
    assert len(s.markers['camera_c']) == counts['/stewart/camera_c/marker']
    assert s.diagnostics and s.legs.values.shape[1] == 6


def test_report_writes_plots_that_show_the_session(bag, tmp_path):
    from stewart_vision.tools.report import main
    from stewart_vision.viz.report import detection_rates, leg_errors, pose_errors
    from stewart_vision.viz.session import load_session
    path, _ = bag
    out = tmp_path / 'report'
    assert main([path, '--output', str(out)]) == 0
    for name in PLOTS:
        png = out / f'{name}.png'
        assert png.exists(), png
        img = matplotlib.image.imread(png)
        assert img.shape == (int(HEIGHT_IN * DPI), int(WIDTH_IN * DPI), 4), (name, img.shape)
        colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert img[..., :3].std() > 0.05 and len(colours) > 20, (name, len(colours))
    md = (out / 'report.md').read_text()
    html = (out / 'report.html').read_text()
    for name in PLOTS:
        assert f'{name}.png' in md and f'{name}.png' in html
    s = load_session(path)
    # The numbers the plots show, against the simulator's ground truth.
    _, err = leg_errors(s)
    assert len(err) >= 20 and np.sqrt(np.mean(err ** 2)) < 2e-4
    _, dp, dr = pose_errors(s)
    assert len(dp) >= 20 and np.abs(dp).max() < 1e-3 and np.abs(dr).max() < np.radians(0.05)
    rates = detection_rates(s)
    assert all(np.median(rates[c][1]) == 1.0 for c in CAMERAS)
    # camera_c was stopped: the estimator said so on /diagnostics, and the report lists it.
    reasons = md.split('## Rejections')[1]
    assert "no markers from ['camera_c']" in reasons, reasons
    assert 'leg error vs truth' in md and 'latency median' in md


def test_report_of_a_missing_bag_is_one_clear_error(tmp_path, capsys):
    from stewart_vision.tools.report import main
    assert main([str(tmp_path / 'nothing'), '--output', str(tmp_path / 'out')]) == 2
    assert 'no bag at' in capsys.readouterr().err


def test_cdr_from_rclpy_reads_back_despite_its_trailing_bytes():
    from rclpy.serialization import serialize_message
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState
    from stewart_vision.viz.session import deserialize_cdr
    ts = get_typestore(Stores.ROS2_JAZZY)
    msg = JointState(name=['leg_1', 'leg_2'], position=[0.07, 0.08])
    msg.header.frame_id = 'base_link'
    raw = serialize_message(msg)
    try:
        ts.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
        strict = 'accepted'
    except SerdeError as exc:
        strict = str(exc)
    out = deserialize_cdr(ts, raw, 'sensor_msgs/msg/JointState')
    assert list(out.name) == ['leg_1', 'leg_2'] and list(out.position) == [0.07, 0.08]
    assert out.header.frame_id == 'base_link'
    assert strict in ('accepted', "CDR message size mismatch for 'sensor_msgs/msg/JointState'.")
