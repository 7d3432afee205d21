"""The viewer node in the running simulated pipeline, heard by a real Foxglove WebSocket client
and by an independent ROS subscriber (its scene core: test/unit/viz/test_scene.py)."""

import asyncio
import base64
import json
import os
import struct
import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from foxglove_layout_topics import LAYOUT, layout_topics
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import LEG_NAMES, load_platform
from stewart_vision.geometry.pose import Pose

PLATFORM = load_platform()


# -- the viewer in the running pipeline -------------------------------------------------------

@pytest.fixture(scope='module')
def live():
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from geometry_msgs.msg import PoseStamped, TransformStamped
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray
    from ros_helpers import Spinner
    from stewart_vision.ros.conversions import msg_to_pose, stamp_to_ns
    from stewart_vision.ros.pipeline import build_nodes
    from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS

    ctx = Context()
    rclpy.init(context=ctx)
    opts = SimpleNamespace(no_sim=False, closed_loop=False, quiet=True, foxglove=True,
                           foxglove_port=0)
    nodes = build_nodes(opts, context=ctx, overrides=[
        Parameter('width', value=320), Parameter('height', value=240),
        Parameter('image_max_width', value=200)])      # the view's images scaled down
    viewer = next(n for n in nodes if n.get_name() == 'viewer')
    heard = Node('independent_listener', context=ctx)
    got = SimpleNamespace(poses={}, legs={}, truth={}, truth_poses={}, markers=[], plate_tf=[],
                          camera_tf=[], camera_pose=[])
    heard.create_subscription(PoseStamped, '/stewart/ground_truth/pose',
                              lambda m: got.truth_poses.__setitem__(
                                  stamp_to_ns(m.header.stamp), msg_to_pose(m.pose)), RESULT_QOS)
    heard.create_subscription(PoseStamped, '/stewart/pose', lambda m: got.poses.__setitem__(
        stamp_to_ns(m.header.stamp), msg_to_pose(m.pose)), RESULT_QOS)
    heard.create_subscription(JointState, '/stewart/leg_lengths', lambda m: got.legs.__setitem__(
        stamp_to_ns(m.header.stamp), np.array(m.position)), RESULT_QOS)
    heard.create_subscription(JointState, '/stewart/ground_truth/leg_lengths',
                              lambda m: got.truth.__setitem__(stamp_to_ns(m.header.stamp),
                                                              np.array(m.position)), RESULT_QOS)
    heard.create_subscription(MarkerArray, '/stewart/platform_markers', got.markers.append,
                              RESULT_QOS)
    heard.create_subscription(TransformStamped, '/stewart/transforms/plate',
                              got.plate_tf.append, RESULT_QOS)
    heard.create_subscription(TransformStamped, '/stewart/transforms/camera_a',
                              got.camera_tf.append, RESULT_QOS)
    heard.create_subscription(PoseStamped, '/stewart/camera_a/camera_pose',
                              lambda m: got.camera_pose.append(msg_to_pose(m.pose)), LATCHED_QOS)
    spin = Spinner(ctx, [*nodes, heard])
    try:
        assert spin.wait_for(lambda: len(got.markers) >= 5 and len(got.legs) >= 5, 90.0), \
            'the pipeline published no markers / leg lengths'
        yield SimpleNamespace(viewer=viewer, got=got, spin=spin)
    finally:
        spin.stop()
        rclpy.try_shutdown(context=ctx)


def decoder(schema_b64: str, name: str):
    """A protobuf message class from the FileDescriptorSet a Foxglove channel advertises."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


async def foxglove_session(port, topics, want, timeout_s=30.0):
    """Connect as the Foxglove app does, subscribe ``topics``, and collect ``want`` messages of
    each: returns (subprotocol, channels by topic, {topic: [(log_time, payload)]})."""
    import websockets
    async with websockets.connect(f'ws://127.0.0.1:{port}', max_size=None,
                                  subprotocols=['foxglove.sdk.v1', 'foxglove.websocket.v1']
                                  ) as ws:
        channels, got = {}, {t: [] for t in topics}
        end = time.monotonic() + timeout_s
        while not set(topics) <= set(channels) and time.monotonic() < end:
            msg = await asyncio.wait_for(ws.recv(), timeout_s)
            if isinstance(msg, str):
                data = json.loads(msg)
                if data['op'] == 'advertise':
                    channels.update({c['topic']: c for c in data['channels']})
        subs = {i + 1: t for i, t in enumerate(topics)}
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': channels[t]['id']} for i, t in subs.items()]}))
        while any(len(v) < want for v in got.values()) and time.monotonic() < end:
            msg = await asyncio.wait_for(ws.recv(), timeout_s)
            if isinstance(msg, bytes):
                # Binary frame: opcode 1 (message data), subscription id (u32 LE), log time
                # (u64 LE, ns), the payload in the channel's encoding.
                op, sub, log_time = struct.unpack_from('<BIQ', msg)
                assert op == 1
                got[subs[sub]].append((log_time, msg[13:]))
        return ws.subprotocol, channels, got


def test_a_foxglove_client_sees_the_plate_at_the_estimated_pose_and_the_images(live):
    port = live.viewer.foxglove_port
    assert port and port != 8765
    topics = ['/scene', '/camera_a/image', '/legs']
    protocol, channels, got = asyncio.run(foxglove_session(port, topics, want=3))
    assert protocol == 'foxglove.sdk.v1'
    assert {'/scene', '/tf', '/legs', '/latency', '/camera_a/image', '/camera_b/image',
            '/camera_c/image'} <= set(channels)
    assert channels['/scene']['schemaName'] == 'foxglove.SceneUpdate'
    assert channels['/scene']['encoding'] == 'protobuf'
    assert channels['/camera_a/image']['schemaName'] == 'foxglove.CompressedImage'
    assert channels['/legs']['encoding'] == 'json'
    for t in topics:
        assert len(got[t]) >= 3, (t, len(got[t]))

    SceneUpdate = decoder(channels['/scene']['schema'], 'foxglove.SceneUpdate')
    checked = 0
    for log_time, payload in got['/scene']:
        scene = SceneUpdate.FromString(payload)
        ents = {e.id: e for e in scene.entities}
        plate = ents['plate']
        stamp = plate.timestamp.seconds * 1_000_000_000 + plate.timestamp.nanos
        assert stamp == log_time and plate.frame_id == 'base_link'
        estimated = live.got.poses[stamp]        # the pose the estimator published
        p, q = plate.cylinders[0].pose.position, plate.cylinders[0].pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], estimated.position, atol=1e-12)
        np.testing.assert_allclose(abs(np.dot([q.x, q.y, q.z, q.w], estimated.quaternion)), 1.0,
                                   atol=1e-12)
        assert {f'leg_{i}' for i in range(1, 7)} | {'camera_a', 'base'} <= set(ents)
        # The simulator's pose as a ghost, translucent.
        ghost = ents['ground_truth'].cylinders[0]
        g = ghost.pose.position
        np.testing.assert_allclose([g.x, g.y, g.z], live.got.truth_poses[stamp].position,
                                   atol=1e-12)
        assert ghost.color.a < plate.cylinders[0].color.a
        leg = ents['leg_1'].lines[0].points
        length = np.linalg.norm([leg[1].x - leg[0].x, leg[1].y - leg[0].y, leg[1].z - leg[0].z])
        assert length == pytest.approx(inverse_kinematics(PLATFORM, estimated).lengths_m[0, 0],
                                       abs=1e-9)
        checked += 1
    assert checked >= 3

    Image = decoder(channels['/camera_a/image']['schema'], 'foxglove.CompressedImage')
    for _, payload in got['/camera_a/image']:
        msg = Image.FromString(payload)
        assert msg.format == 'jpeg' and msg.frame_id == 'camera_a_optical_frame'
        img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (150, 200, 3) and img.std() > 10       # image_max_width

    for log_time, payload in got['/legs']:
        row = json.loads(payload)
        np.testing.assert_allclose(np.array(row['extension_mm']) / 1e3, live.got.legs[log_time],
                                   atol=1e-12)
        if log_time in live.got.truth:
            np.testing.assert_allclose(np.array(row['error_mm']) / 1e3,
                                       live.got.legs[log_time] - live.got.truth[log_time],
                                       atol=1e-12)
    # The layout file opens channels the server has.
    layout = json.loads(open(LAYOUT, encoding='utf-8').read())
    assert layout_topics(layout) <= set(channels), layout_topics(layout) - set(channels)
    # Images are subscribed only while a client watches them.
    assert live.spin.wait_for(lambda: all(live.viewer.feed.mode(('image', c)) is None
                                          for c in live.viewer.cameras), 5.0)


def test_platform_markers_and_transforms_follow_the_estimated_pose(live):
    from visualization_msgs.msg import Marker
    from stewart_vision.ros.conversions import msg_to_pose, stamp_to_ns
    got = live.got
    checked = 0
    for array in list(got.markers):
        by_ns = {}
        for m in array.markers[1:]:
            by_ns.setdefault(m.ns, []).append(m)
        assert array.markers[0].action == Marker.DELETEALL
        plate = by_ns['plate'][0]
        stamp = stamp_to_ns(plate.header.stamp)
        if stamp not in got.poses:
            continue
        pose = got.poses[stamp]
        assert plate.type == Marker.CYLINDER and plate.header.frame_id == 'base_link'
        assert msg_to_pose(plate.pose).distance_to(pose)[0] < 1e-12
        ik = inverse_kinematics(PLATFORM, pose)
        for i in range(6):
            line = by_ns[f'leg_{i + 1}'][0]
            assert line.type == Marker.LINE_LIST
            a, b = (np.array([p.x, p.y, p.z]) for p in line.points)
            np.testing.assert_allclose(a, PLATFORM.lower_joints_base[i], atol=1e-12)
            assert np.linalg.norm(b - a) == pytest.approx(ik.lengths_m[0, i], abs=1e-9)
        checked += 1
    assert checked >= 3
    for t in got.plate_tf[-5:]:
        assert t.header.frame_id == 'base_link' and t.child_frame_id == 'plate'
        pose = got.poses[stamp_to_ns(t.header.stamp)]
        tr, q = t.transform.translation, t.transform.rotation
        assert Pose([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]).distance_to(pose)[0] < 1e-12
    assert got.camera_tf and got.camera_pose
    t = got.camera_tf[-1]
    assert t.child_frame_id == 'camera_a_optical_frame'
    tr, q = t.transform.translation, t.transform.rotation
    assert Pose([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]).distance_to(got.camera_pose[-1])[0] \
        < 1e-12


def listening_addresses(port):
    """Local addresses (hex, as /proc/net/tcp writes them) of the sockets listening on port."""
    out = []
    for name in ('/proc/net/tcp', '/proc/net/tcp6'):
        if not os.path.exists(name):
            continue
        for line in open(name).read().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(':')
            if state == '0A' and int(hex_port, 16) == port:
                out.append(address)
    return out


def test_the_server_listens_on_loopback_only(live):
    addresses = listening_addresses(live.viewer.foxglove_port)
    assert addresses == ['0100007F'], addresses      # 127.0.0.1, nothing else


def test_a_taken_port_is_one_clear_error(ros_context):
    import socket
    from rclpy.parameter import Parameter
    from stewart_vision.ros.viewer import ViewerNode
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match=f'cannot serve Foxglove on 127.0.0.1:{port}'):
            ViewerNode(context=ros_context,
                       parameter_overrides=[Parameter('foxglove_port', value=port)])


def test_pipeline_takes_the_foxglove_flags():
    from stewart_vision.ros.pipeline import parse
    opts = parse(['pipeline', '--foxglove', '--foxglove-port', '9001', '--ros-args'])
    assert opts.foxglove and opts.foxglove_port == 9001
    assert not parse(['pipeline']).foxglove and parse(['pipeline']).foxglove_port == 8765


def test_the_viewer_reports_on_diagnostics(live):
    now = time.monotonic()
    status = dict(live.viewer.diagnostics.statuses(now))['view']
    assert status.level == 0 and status.values['scenes_sent'] > 0, status
    later = dict(live.viewer.diagnostics.statuses(now + 5.0))['view']
    assert later.level == 1 and 'no new pose' in later.message


def test_in_process_the_viewer_polls_markers_camera_info_pose_and_legs(live):
    """In the pipeline's process the viewer takes the eight per-set messages (markers,
    camera_info, pose, leg lengths) without an executor wake: no DDS subscription of its own
    on those topics, and yet every camera's markers, camera_info and frame rate, the poses
    and the leg lengths with their latency reach it."""
    viewer = live.viewer
    topics = {s.topic_name for s in viewer.subscriptions}
    for cam in viewer.cameras:
        assert f'/stewart/{cam}/marker' not in topics
        assert f'/stewart/{cam}/camera_info' not in topics
    assert '/stewart/pose' not in topics and '/stewart/leg_lengths' not in topics
    from stewart_vision.ros import intra_process
    polled = [s for s in intra_process.hub(viewer.context).endpoints(viewer)
              if isinstance(s, intra_process.PolledSubscription)]
    assert len(polled) == 2 * len(viewer.cameras) + 2
    assert live.spin.wait_for(lambda: all(s.delivered > 0 for s in polled), 10.0)
    assert set(viewer.infos) == set(viewer.cameras)
    now = time.monotonic()
    assert all(viewer.status.fps(c, now) > 0 for c in viewer.cameras)
    assert all(any(len(v) == 4 for v in viewer.markers[c].values()) for c in viewer.cameras)
    # the hand-over time travels with each camera_info (what the latency series counts from)
    assert viewer.frame_wall and all(0 < t <= time.monotonic() for t in viewer.frame_wall.values())
    assert viewer.poses and viewer.legs
    # the leg lengths the viewer holds are the ones published on DDS for that stamp
    common = set(viewer.legs) & set(live.got.legs)
    assert common
    for stamp in common:
        np.testing.assert_array_equal(viewer.legs[stamp], live.got.legs[stamp])


def test_the_latency_is_timed_whatever_order_the_topics_switched_in(ros_context, cameras):
    """The leg lengths' in-process publisher appears before camera_info's (so their polled
    hand-overs register in that order): a set's camera_info is still taken before its leg
    lengths, and the latency is the time between the two hand-overs."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Header
    from stewart_vision.ros import topics
    from stewart_vision.ros.conversions import camera_info_msg, ns_to_stamp
    from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
    from stewart_vision.ros.viewer import ViewerNode
    ns = '/order_test'
    viewer = ViewerNode(context=ros_context, namespace=ns,
                        parameter_overrides=[Parameter('foxglove', value=False)])
    ik = Node('ik', namespace=ns, context=ros_context)
    cam = Node('cam', namespace=ns, context=ros_context)
    viewer.worker.stop()    # its worker would hand the timed rows to Foxglove: poll here
    try:
        legs_pub = topics.publisher(ik, topics.LEGS, 'leg_lengths', RESULT_QOS)
        viewer.feed.update()
        info_pub = topics.publisher(cam, topics.CAMERA_INFO, 'camera_a/camera_info',
                                    SENSOR_QOS)
        viewer.feed.update()
        stamp = ns_to_stamp(5_000_000_000)
        t0 = time.monotonic()
        info_pub.publish(camera_info_msg(cameras['camera_a'], Header(
            stamp=stamp, frame_id='camera_a_optical_frame')))
        time.sleep(0.02)
        legs_pub.publish(topics.LegLengths(Header(stamp=stamp, frame_id='base_link'),
                                           tuple(f'leg_{i}' for i in range(1, 7)), (0.1,) * 6))
        t1 = time.monotonic()
        viewer.feed.poll()
        with viewer._lock:
            pending = list(viewer._legs_pending)
        assert pending, 'the leg lengths never reached the viewer'
        assert pending[0][1] is not None, 'the latency was not timed'
        assert 0.02 <= pending[0][1] <= t1 - t0
    finally:
        viewer.destroy_node()
        ik.destroy_node()
        cam.destroy_node()


class WakeRig:
    """A viewer in-process beside an IK and an estimator publisher, its worker's wait
    wrapped: ``woken`` holds the times of the passes a wake started (a wait that returned
    True), not the 50 ms polls."""

    def __init__(self, context):
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from stewart_vision.ros import topics
        from stewart_vision.ros.qos import RESULT_QOS
        from stewart_vision.ros.viewer import ViewerNode
        ns = '/wake_test'
        self.ik = Node('ik', namespace=ns, context=context)
        self.est = Node('est', namespace=ns, context=context)
        self.legs_pub = topics.publisher(self.ik, topics.LEGS, 'leg_lengths', RESULT_QOS)
        self.pose_pub = topics.publisher(self.est, topics.ESTIMATE, 'pose', RESULT_QOS)
        self.viewer = ViewerNode(context=context, namespace=ns,
                                 parameter_overrides=[Parameter('foxglove', value=False)])
        assert self.viewer.feed.mode('leg_lengths') == 'polled'
        self.woken = []
        event = self.viewer.worker._wake
        real_wait = event.wait

        def counting_wait(timeout=None):
            hit = real_wait(timeout)
            if hit:
                self.woken.append(time.monotonic())
            return hit
        event.wait = counting_wait

    def publish_set(self, k: int) -> None:
        from std_msgs.msg import Header
        from stewart_vision.ros import topics
        from stewart_vision.ros.conversions import ns_to_stamp
        stamp = ns_to_stamp(1_000_000_000 * (k + 1))
        self.pose_pub.publish(topics.Estimate(Header(stamp=stamp, frame_id='base_link'),
                                              Pose([0, 0, 0.2])))
        self.legs_pub.publish(topics.LegLengths(Header(stamp=stamp, frame_id='base_link'),
                                                tuple(LEG_NAMES), (0.1,) * 6))

    def wait_woken(self, timeout_s: float = 2.0) -> bool:
        end = time.monotonic() + timeout_s
        while not self.woken and time.monotonic() < end:
            time.sleep(0.005)
        return bool(self.woken)

    def close(self) -> None:
        self.viewer.destroy_node()
        self.ik.destroy_node()
        self.est.destroy_node()


def test_a_sets_leg_lengths_wake_the_worker_once(ros_context):
    """The polled hand-over of a set's leg lengths wakes the worker (notify); draining them
    must not wake it a second time (a second pass, pause and poll per set for nothing)."""
    rig = WakeRig(ros_context)
    try:
        time.sleep(0.2)
        rig.woken.clear()
        for k in range(5):
            rig.publish_set(k)
            assert rig.wait_woken(), f'set {k}: the worker was not woken'
            time.sleep(0.25)      # a second wake (the drain's) would come within a pass
            assert len(rig.woken) == 1, f'set {k}: {len(rig.woken)} woken worker passes'
            rig.woken.clear()
    finally:
        rig.close()


def test_with_nobody_on_tf_nothing_is_built(ros_context):
    """publish_scene returns before building anything while nobody subscribes to what it
    would send; a /tf (or /tf_static) subscriber alone makes it send the transforms."""
    from rclpy.parameter import Parameter
    from stewart_vision.ros.scene_msgs import TfSender
    from stewart_vision.ros.viewer import ViewerNode

    class Counted:
        def __init__(self):
            self.subscribers, self.sent = 0, []

        def get_subscription_count(self):
            return self.subscribers

        def publish(self, msg):
            self.sent.append(msg)
    viewer = ViewerNode(context=ros_context, namespace='/nobody_test',
                        parameter_overrides=[Parameter('foxglove', value=False)])
    try:
        viewer.tf = TfSender(Counted(), Counted(), SimpleNamespace)
        viewer.poses[1] = Pose([0.0, 0.0, 0.2])
        built = []
        models = viewer.camera_models
        viewer.camera_models = lambda: built.append(1) or models()
        viewer.publish_scene(1)
        assert built == [] and viewer.tf.tf_pub.sent == []
        viewer.tf.tf_pub.subscribers = 1
        viewer.publish_scene(1)
        assert built == [1] and len(viewer.tf.tf_pub.sent) == 1
    finally:
        viewer.destroy_node()
