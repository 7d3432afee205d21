"""In-process delivery (stewart_vision.ros.intra_process, stewart_vision.ros.topics): in one
process a camera frame reaches the detector as the very array that was published (no
serialisation), a subscriber in another process still receives image_raw through DDS with the
same pixels, each frame is processed once, a subscriber that falls behind gets the newest
values, not a backlog, and a callback receives the same type with the same values whichever
way an item came."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.ros import intra_process, topics
from stewart_vision.ros.conversions import ns_to_stamp, stamp_to_ns
from stewart_vision.ros.marker_detector import MarkerDetectorNode
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS

W, H = 64, 48

FAR_SUBSCRIBER = textwrap.dedent('''
    import sys, time
    import numpy as np
    import rclpy
    from sensor_msgs.msg import Image
    sys.path.insert(0, sys.argv[1])
    from stewart_vision.ros.qos import SENSOR_QOS
    rclpy.init()
    node = rclpy.create_node('far_viewer', namespace='/stewart')
    got = []
    node.create_subscription(Image, 'camera_a/image_raw', got.append, SENSOR_QOS)
    end = time.monotonic() + 30
    while len(got) < 3 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    for m in got:
        data = np.frombuffer(m.data, np.uint8)
        print(m.header.stamp.sec, m.header.stamp.nanosec, m.width, m.height, int(data.sum()),
              flush=True)
''')


def frame(i):
    """A frame whose pixels identify it (value i at a few pixels)."""
    img = np.full((H, W, 3), 90, np.uint8)
    img[i % H, :, 0] = (i * 7) % 256
    return img


def _camera_and_detector(ros_context):
    cam = Node('camera_a', namespace='/stewart', context=ros_context)
    pub = topics.publisher(cam, topics.FRAME, 'camera_a/image_raw', SENSOR_QOS)
    from rclpy.parameter import Parameter
    detector = MarkerDetectorNode(context=ros_context, parameter_overrides=[
        Parameter('cameras', value=['camera_a'])])
    seen = []
    original = detector._on_image

    def spy(c, msg):
        seen.append((stamp_to_ns(msg.header.stamp), msg))
        original(c, msg)
    detector._on_image = spy
    return cam, pub, detector, seen


def test_a_frame_reaches_the_detector_in_process_without_serialisation(ros_context):
    cam, pub, detector, seen = _camera_and_detector(ros_context)
    probe = Node('probe', namespace='/stewart', context=ros_context)
    markers = []
    probe.create_subscription(topics.MARKER.msg_type, 'camera_a/marker', markers.append,
                              RESULT_QOS)
    spin = Spinner(ros_context, [cam, detector, probe])
    published = {}
    try:
        for i in range(5):
            stamp = ns_to_stamp(10**9 + i * 10**8)
            img = intra_process.readonly(frame(i))
            published[stamp_to_ns(stamp)] = img
            pub.publish(topics.Frame(Header(stamp=stamp, frame_id='camera_a_optical_frame'),
                                     img))
            assert spin.wait_for(lambda: len(seen) > i, 5.0)
        assert spin.wait_for(lambda: len(markers) >= 3, 10.0)   # markers still reach DDS
    finally:
        spin.stop()
    assert [s for s, _ in seen] == sorted(published)
    for stamp, msg in seen:
        # The detector got the published array itself: no copy, no serialisation.
        assert isinstance(msg, topics.Frame)
        assert msg.image is published[stamp]
        assert msg.header.frame_id == 'camera_a_optical_frame'
    # Nobody outside the process subscribed to image_raw: nothing went to DDS.
    assert pub.dds == 0 and pub.local == 5
    assert {stamp_to_ns(m.header.stamp) for m in markers} <= set(published)


def test_a_subscriber_in_another_process_still_receives_image_raw(ros_context):
    cam, pub, detector, seen = _camera_and_detector(ros_context)
    far = subprocess.Popen([sys.executable, '-c', FAR_SUBSCRIBER, ROOT], stdout=subprocess.PIPE,
                           text=True, env=dict(os.environ))
    spin = Spinner(ros_context, [cam, detector])
    sums = {}
    try:
        # Wait until the far subscriber is discovered (detector + far viewer).
        assert spin.wait_for(lambda: pub.get_subscription_count() >= 2, 20.0)
        i = 0
        while far.poll() is None and i < 200:
            stamp = ns_to_stamp(2 * 10**9 + i * 10**8)
            img = frame(i)
            sums[(stamp.sec, stamp.nanosec)] = int(img.sum())
            pub.publish(topics.Frame(Header(stamp=stamp, frame_id='camera_a_optical_frame'),
                                     intra_process.readonly(img)))
            time.sleep(0.1)
            i += 1
        out, _ = far.communicate(timeout=10)
    finally:
        if far.poll() is None:
            far.kill()
        spin.stop()
    lines = [line.split() for line in out.strip().splitlines()]
    assert len(lines) >= 3
    for sec, nsec, w, h, total in lines:
        assert (int(w), int(h)) == (W, H)
        assert sums[(int(sec), int(nsec))] == int(total)       # the same pixels
    assert pub.dds >= 3
    # In-process the detector still got every frame once, although DDS carried copies too.
    stamps = [s for s, _ in seen]
    assert len(stamps) == len(set(stamps)) >= len(sums) - 2


def test_a_slow_subscriber_gets_the_newest_values_not_a_backlog(ros_context):
    talker = Node('talker', namespace='/stewart', context=ros_context)
    pub = topics.publisher(talker, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    listener = Node('listener', namespace='/stewart', context=ros_context)
    got = []
    sub = topics.subscribe(listener, topics.MARKER, 'camera_a/marker', RESULT_QOS, got.append)
    for i in range(6):       # the listener's executor is not spinning yet
        pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(i)), None))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    for _ in range(5):
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    # RESULT_QOS keeps the last 2: the newest two arrive, in order, the older four are dropped.
    assert [stamp_to_ns(m.header.stamp) for m in got] == [4, 5]
    assert sub.dropped == 4
    hub = intra_process.hub(ros_context)
    assert hub.endpoints(listener) == [sub]
    hub.forget_node(listener)
    hub.forget_node(talker)
    assert pub.local_subscribers() == [] and not hub.has_publisher(listener, 'camera_a/marker')


def test_disabled_everything_goes_through_dds(ros_context):
    intra_process.set_enabled(False)
    try:
        cam, pub, detector, seen = _camera_and_detector(ros_context)
        spin = Spinner(ros_context, [cam, detector])
        try:
            assert spin.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
            for i in range(30):
                pub.publish(topics.Frame(Header(stamp=ns_to_stamp(10**9 + i)), frame(i)))
                if spin.wait_for(lambda: len(seen) > 0, 0.1):
                    break
        finally:
            spin.stop()
    finally:
        intra_process.set_enabled(True)
    # Through DDS the callback still gets a Frame, converted at the subscription.
    assert seen and all(isinstance(m, topics.Frame) for _, m in seen)
    for stamp, m in seen:
        assert np.array_equal(m.image, frame(stamp - 10**9))
    assert pub.local == 0 and pub.dds >= 1


def test_a_destroyed_node_leaves_the_registry(ros_context):
    """A node's registrations go with it: a publisher afterwards finds no in-process
    subscriber and goes to DDS (before, the registry kept the destroyed detector, and every
    later frame was offered to it first)."""
    cam, pub, detector, seen = _camera_and_detector(ros_context)
    assert len(pub.local_subscribers()) == 1
    detector.destroy_node()
    assert pub.local_subscribers() == []
    cam.destroy_node()


def test_a_polled_subscriber_is_never_woken_and_gets_the_newest(ros_context):
    """A polled subscriber: the publisher only queues (no DDS message when it is the only
    subscriber), the newest ``depth`` wait, drain() delivers them on the calling thread with
    the hand-over time."""
    import threading
    # a namespace of its own: no DDS subscriber left from another test can match
    cam = Node('camera_a', namespace='/polled_test', context=ros_context)
    pub = topics.publisher(cam, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    viewer = Node('viewer', namespace='/polled_test', context=ros_context)
    hub = intra_process.hub(ros_context)
    assert hub.has_publisher(viewer, 'camera_a/marker')
    assert not hub.has_publisher(viewer, 'camera_b/marker')
    got = []
    handle = hub.polled(
        viewer, 'camera_a/marker', RESULT_QOS,
        lambda obj, t: got.append((obj, t, threading.current_thread().name)), depth=3)
    t0 = time.monotonic()
    for i in range(5):
        pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(i + 1)), None))
    assert got == [] and pub.dds == 0 and handle.dropped == 2
    assert handle.drain() == 3
    assert [stamp_to_ns(o.header.stamp) for o, _, _ in got] == [3, 4, 5]
    assert all(t0 <= t <= time.monotonic() for _, t, _ in got)
    assert {name for _, _, name in got} == {threading.current_thread().name}
    hub.unsubscribe(viewer, handle)
    pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(9)), None))
    assert handle.drain() == 0 and pub.dds == 0    # nobody subscribes: nothing built
    # notify: on the publisher's thread after each hand-over, once the DDS publish is done
    # (a DDS subscriber is not kept waiting for the one polled).
    dds_sub = cam.create_subscription(topics.MARKER.msg_type, 'camera_a/marker',
                                      lambda m: None, RESULT_QOS)
    end = time.monotonic() + 5.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    heard = []
    notified = hub.polled(
        viewer, 'camera_a/marker', RESULT_QOS, lambda obj, t: None,
        notify=lambda: heard.append((pub.dds, len(notified.queue))))
    pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(10)), None))
    assert heard == [(1, 1)]                       # after the DDS publish, queued already
    cam.destroy_subscription(dds_sub)
    viewer.destroy_node()
    cam.destroy_node()


def test_a_callback_gets_the_same_item_in_process_and_over_dds(ros_context):
    """One publisher, two subscribers of each result topic: one in-process, one with no
    in-process side (so the publisher also goes to DDS). Both callbacks get the same type
    with the same values; the DDS pose has no leg solution (the IK computes its own) but the
    twist of its own stamp."""
    from stewart_vision.estimation.motion import Twist
    from stewart_vision.geometry.kinematics import inverse_kinematics
    from stewart_vision.geometry.platform import LEG_NAMES, load_platform
    from stewart_vision.geometry.pose import Pose
    ns = '/same_test'
    platform = load_platform()
    src = Node('src', namespace=ns, context=ros_context)
    near_node = Node('near', namespace=ns, context=ros_context)
    far_node = Node('far', namespace=ns, context=ros_context)
    near = {'marker': [], 'pose': [], 'legs': []}
    far = {'marker': [], 'pose': [], 'legs': []}
    kinds = {'marker': (topics.MARKER, 'camera_a/marker'), 'legs': (topics.LEGS, 'leg_lengths')}
    pubs = {k: topics.publisher(src, kind, topic, RESULT_QOS) for k, (kind, topic) in
            kinds.items()}
    pubs['pose'] = topics.publisher(src, topics.ESTIMATE, 'pose', RESULT_QOS)
    twist_pub = src.create_publisher(TwistStamped, 'twist', RESULT_QOS)
    for got, node in ((near, near_node), (far, far_node)):
        if got is far:
            intra_process.set_enabled(False)
        try:
            for k, (kind, topic) in kinds.items():
                topics.subscribe(node, kind, topic, RESULT_QOS, got[k].append)
            topics.subscribe_estimates(node, 'pose', 'twist', RESULT_QOS, got['pose'].append)
        finally:
            intra_process.set_enabled(True)
    spin = Spinner(ros_context, [src, near_node, far_node])
    try:
        assert spin.wait_for(lambda: all(p.get_subscription_count() >= 1 for p in
                                         pubs.values()) and twist_pub.get_subscription_count()
                             >= 1, 10.0)
        time.sleep(0.2)
        pose = Pose.from_rpy(0.001, -0.002, platform.home_height_m, 0.01, 0.0, -0.02)
        twist = Twist(np.array([0.01, 0.0, -0.02]), np.array([0.0, 0.1, 0.0]))
        header = Header(stamp=ns_to_stamp(3 * 10**9), frame_id='base_link')
        corners = np.array([[10.0, 10.0], [20.0, 10.5], [20.0, 20.0], [9.5, 20.0]])
        tw = TwistStamped(header=header)
        (tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z) = twist.linear.tolist()
        (tw.twist.angular.x, tw.twist.angular.y, tw.twist.angular.z) = twist.angular.tolist()
        twist_pub.publish(tw)                   # before its pose, as the estimator does
        time.sleep(0.1)
        pubs['marker'].publish(topics.MarkerCorners(header, corners))
        pubs['pose'].publish(topics.Estimate(header, pose, inverse_kinematics(platform, pose),
                                             platform, twist))
        pubs['legs'].publish(topics.LegLengths(header, LEG_NAMES, (0.1,) * 6, (0.01,) * 6))
        assert spin.wait_for(lambda: all(got[k] for got in (near, far) for k in got), 10.0)
    finally:
        spin.stop()
    for got in (near, far):
        assert {k: type(v[0]) for k, v in got.items()} == {
            'marker': topics.MarkerCorners, 'pose': topics.Estimate, 'legs': topics.LegLengths}
        assert got['marker'][0].header == header
        np.testing.assert_array_equal(got['marker'][0].corners, corners)
        assert got['pose'][0].pose.distance_to(pose)[0] < 1e-12
        np.testing.assert_allclose(got['pose'][0].twist.linear, twist.linear, atol=1e-15)
        np.testing.assert_allclose(got['pose'][0].twist.angular, twist.angular, atol=1e-15)
        assert got['legs'][0].position == (0.1,) * 6 and got['legs'][0].velocity == (0.01,) * 6
    assert all(len(v) == 1 for v in near.values())     # a copy that came both ways: once
    assert near['pose'][0].legs is not None and far['pose'][0].legs is None
    assert all(p.local == 1 and p.dds == 1 for p in pubs.values())


def test_in_process_hand_over_follows_rclpys_qos_compatibility(ros_context):
    """A best-effort publisher reaches no reliable subscription in-process, nor a volatile one
    a transient-local subscription (what DDS refuses), and both the other way round."""
    node = Node('qos_probe', namespace='/qos_test', context=ros_context)
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    reliable = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    cases = [(best_effort, reliable, False), (reliable, best_effort, True),
             (reliable, latched, False), (latched, reliable, True)]
    for i, (offered, requested, reaches) in enumerate(cases):
        pub = topics.publisher(node, topics.MARKER, f'topic_{i}', offered)
        sub = topics.subscribe(node, topics.MARKER, f'topic_{i}', requested, lambda m: None)
        assert (pub.local_subscribers() == [sub]) == reaches, (offered, requested)
    node.destroy_node()


def _spin_until(ros_context, nodes, done, timeout=5.0):
    ex = SingleThreadedExecutor(context=ros_context)
    for n in nodes:
        ex.add_node(n)
    end = time.monotonic() + timeout
    try:
        while not done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
    return done()


def test_a_message_that_does_not_convert_is_counted_and_skipped(ros_context):
    """Without on_error a bad message (a yuv422 image where rgb8/bgr8/mono8 are allowed) is
    counted and skipped, as subscribe_dds skips it: the spin goes on and the next good image
    arrives."""
    from sensor_msgs.msg import Image
    from stewart_vision.ros.conversions import image_to_msg
    ns = '/bad_msg_test'
    src = Node('src', namespace=ns, context=ros_context)
    dst = Node('dst', namespace=ns, context=ros_context)
    raw = src.create_publisher(Image, 'camera_a/image_raw', SENSOR_QOS)
    got = []
    sub = topics.subscribe(dst, topics.FRAME, 'camera_a/image_raw', SENSOR_QOS, got.append)
    assert _spin_until(ros_context, [src, dst], lambda: raw.get_subscription_count() >= 1)
    bad = Image(header=Header(stamp=ns_to_stamp(1)), height=H, width=W, encoding='yuv422',
                step=2 * W, data=bytes(2 * W * H))
    raw.publish(bad)
    _spin_until(ros_context, [src, dst], lambda: False, timeout=0.5)
    raw.publish(image_to_msg(frame(2), Header(stamp=ns_to_stamp(2))))
    assert _spin_until(ros_context, [src, dst], lambda: got)
    assert sub.bad == 1 and [stamp_to_ns(f.header.stamp) for f in got] == [2]
    np.testing.assert_array_equal(got[0].image, frame(2))
    src.destroy_node()
    dst.destroy_node()


def test_distinct_in_process_items_with_one_header_all_arrive(ros_context):
    """Two markers published in-process with the same stamp and frame are two items (over DDS
    both would arrive): only a DDS copy of an in-process item is dropped."""
    ns = '/same_header_test'
    talker = Node('talker', namespace=ns, context=ros_context)
    listener = Node('listener', namespace=ns, context=ros_context)
    pub = topics.publisher(talker, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    got = []
    sub = topics.subscribe(listener, topics.MARKER, 'camera_a/marker', RESULT_QOS, got.append)
    header = Header(stamp=ns_to_stamp(7), frame_id='camera_a_optical_frame')
    first, second = np.zeros((4, 2)), np.ones((4, 2))
    pub.publish(topics.MarkerCorners(header, first))
    assert _spin_until(ros_context, [listener], lambda: len(got) == 1)
    pub.publish(topics.MarkerCorners(header, second))
    assert _spin_until(ros_context, [listener], lambda: len(got) == 2, timeout=1.0)
    assert got[0].corners is first and got[1].corners is second and sub.duplicates == 0
    talker.destroy_node()
    listener.destroy_node()


def test_no_message_is_built_or_published_without_a_subscriber(ros_context):
    """With no subscriber at all, or only in-process ones, nothing is built for DDS; a
    TRANSIENT_LOCAL publisher still publishes (a late subscriber gets the last message)."""
    from rclpy.qos import HistoryPolicy
    ns = '/no_sub_test'
    node = Node('cam', namespace=ns, context=ros_context)
    built = []

    def to_msg(item):
        built.append(item)
        return topics.marker_to_msg(item)
    pub = topics.publisher(node, topics.MARKER, 'camera_a/marker', RESULT_QOS, to_msg)
    pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(1)), None))
    assert built == [] and pub.dds == 0
    latched = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_latched = topics.publisher(node, topics.MARKER, 'camera_a/latched', latched, to_msg)
    pub_latched.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(2)), None))
    assert len(built) == 1 and pub_latched.dds == 1
    late = Node('late', namespace=ns, context=ros_context)
    heard = []
    late.create_subscription(topics.MARKER.msg_type, 'camera_a/latched', heard.append, latched)
    assert _spin_until(ros_context, [node, late], lambda: heard, timeout=10.0)
    assert stamp_to_ns(heard[0].header.stamp) == 2
    late.destroy_node()
    node.destroy_node()


def test_a_collected_node_leaves_no_endpoints_to_a_new_one():
    """The registry is keyed by the node itself, not its id(): a node collected without
    destroy_node leaves nothing that a later node at the same address inherits."""

    class Owner:            # what the hub needs of a node for a polled subscription
        def resolve_topic_name(self, topic):
            return '/gc_test/' + topic
    hub = intra_process.Hub()
    for _ in range(20):
        gone = Owner()
        hub.polled(gone, 'camera_a/marker', RESULT_QOS, lambda item, t: None)
        address = id(gone)
        del gone            # freed at once: the next Owner usually takes its memory
        owner = Owner()
        if id(owner) == address:
            break
    else:
        import pytest
        pytest.skip("no object was allocated at the collected one's address")
    assert hub.endpoints(owner) == []


def test_delivered_arrays_are_read_only(ros_context):
    """A frame converted from DDS (raw or compressed) and the detector's published corners are
    read-only, as the in-process frame is: one subscriber cannot change another's item."""
    from stewart_vision.ros.conversions import encode_compressed, image_to_msg
    img = frame(3)
    raw = topics.frame_from_msg(image_to_msg(img, Header()))
    packed = topics.frame_from_compressed(encode_compressed(img, Header(), 'png'))
    np.testing.assert_array_equal(raw.image, img)
    np.testing.assert_array_equal(packed.image, img)
    assert not raw.image.flags.writeable and not packed.image.flags.writeable
    from rclpy.parameter import Parameter
    ns = '/readonly_test'
    detector = MarkerDetectorNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter('cameras', value=['camera_a'])])
    listener = Node('listener', namespace=ns, context=ros_context)
    got = []
    topics.subscribe(listener, topics.MARKER, 'camera_a/marker', RESULT_QOS, got.append)

    class Found:
        corners = [[1.0, 2.0], [3.0, 2.0], [3.0, 4.0], [1.0, 4.0]]
        centroid, area = (2.0, 3.0), 4.0
    detector._publish_result('camera_a', Header(stamp=ns_to_stamp(5)), Found())
    assert _spin_until(ros_context, [listener], lambda: got)
    assert not got[0].corners.flags.writeable
    np.testing.assert_array_equal(got[0].corners, Found.corners)
    listener.destroy_node()
    detector.destroy_node()


def test_leg_lengths_that_name_other_joints_do_not_convert():
    """LEGS takes leg_1..leg_6 in order with six positions (and no or six rates) and nothing
    else, for every subscriber (the leg controller, the monitor, the viewer)."""
    import pytest
    from sensor_msgs.msg import JointState
    names = [f'leg_{i}' for i in range(1, 7)]
    ok = topics.legs_from_msg(JointState(name=names, position=[0.1] * 6))
    assert ok.position == (0.1,) * 6 and ok.velocity == ()
    for bad in (JointState(name=names[::-1], position=[0.1] * 6),
                JointState(name=names[:5], position=[0.1] * 5),
                JointState(name=names, position=[0.1] * 5),
                JointState(name=names, position=[0.1] * 6, velocity=[0.0] * 3)):
        with pytest.raises(ValueError, match='leg_1'):
            topics.legs_from_msg(bad)


def test_a_trigger_while_a_wake_moves_to_tasks_is_submitted_not_lost():
    """Wake.use (the hub's switch from a guard condition to tasks) racing a publisher's
    trigger: the trigger lands while the guard condition is being destroyed, and must reach
    the submitter rather than raise (which would make the subscription forget its node)."""
    import threading

    class Guard:
        destroyed = False

        def trigger(self):
            if self.destroyed:
                raise RuntimeError('guard condition destroyed')

    class FakeNode:
        def create_guard_condition(self, callback, callback_group=None):
            return Guard()

        def destroy_guard_condition(self, guard):
            guard.destroyed = True
            time.sleep(0.2)              # the window a publisher's trigger can land in

    class FakeHub:
        _submitters = {}

    node, submitted, errors = FakeNode(), [], []
    wake = intra_process.Wake(FakeHub(), node, 'the callback')
    switch = threading.Thread(target=wake.use, args=(node, submitted.append))
    switch.start()
    time.sleep(0.05)

    def trigger():
        try:
            wake.trigger()
        except Exception as exc:  # noqa: BLE001 - what the test looks for
            errors.append(exc)
    trigger()
    switch.join()
    trigger()
    assert errors == [] and submitted == ['the callback', 'the callback'], (errors, submitted)
