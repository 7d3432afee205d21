"""Intra-process delivery (stewart_vision.ros.intra_process): in one process a camera frame
reaches the detector as the very array that was published (no serialisation), a subscriber in
another process still receives image_raw through DDS with the same pixels, each frame is
processed once, and a subscriber that falls behind gets the newest values, not a backlog."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
from geometry_msgs.msg import PolygonStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.ros import intra_process
from stewart_vision.ros.conversions import msg_to_image, ns_to_stamp, stamp_to_ns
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
    pub = intra_process.publisher(cam, cam.create_publisher(
        Image, 'camera_a/image_raw', SENSOR_QOS))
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
    probe.create_subscription(PolygonStamped, 'camera_a/marker', markers.append, RESULT_QOS)
    spin = Spinner(ros_context, [cam, detector, probe])
    published = {}
    try:
        for i in range(5):
            stamp = ns_to_stamp(10**9 + i * 10**8)
            img = intra_process.readonly(frame(i))
            published[stamp_to_ns(stamp)] = img
            pub.publish(intra_process.LocalImage(
                Header(stamp=stamp, frame_id='camera_a_optical_frame'), img))
            assert spin.wait_for(lambda: len(seen) > i, 5.0)
        assert spin.wait_for(lambda: len(markers) >= 3, 10.0)   # markers still reach DDS
    finally:
        spin.stop()
    assert [s for s, _ in seen] == sorted(published)
    for stamp, msg in seen:
        # The detector got the published array itself: no copy, no serialisation.
        assert isinstance(msg, intra_process.LocalImage)
        assert msg_to_image(msg) is published[stamp]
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
            pub.publish(intra_process.LocalImage(
                Header(stamp=stamp, frame_id='camera_a_optical_frame'),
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
    pub = intra_process.publisher(talker, talker.create_publisher(
        PolygonStamped, 'camera_a/marker', RESULT_QOS))
    listener = Node('listener', namespace='/stewart', context=ros_context)
    got = []
    intra_process.subscribe(listener, listener.create_subscription(
        PolygonStamped, 'camera_a/marker', got.append, RESULT_QOS))
    for i in range(6):       # the listener's executor is not spinning yet
        pub.publish(intra_process.LocalMarker(Header(stamp=ns_to_stamp(i)), None))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    for _ in range(5):
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    # RESULT_QOS keeps the last 2: the newest two arrive, in order, the older four are dropped.
    assert [stamp_to_ns(m.header.stamp) for m in got] == [4, 5]
    assert listener._intra_process_subscribers[0].dropped == 4
    intra_process.unsubscribe_node(listener)
    intra_process.unsubscribe_node(talker)


def test_disabled_everything_goes_through_dds(ros_context):
    intra_process.set_enabled(False)
    try:
        cam, pub, detector, seen = _camera_and_detector(ros_context)
        spin = Spinner(ros_context, [cam, detector])
        try:
            assert spin.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
            for i in range(30):
                pub.publish(intra_process.LocalImage(Header(stamp=ns_to_stamp(10**9 + i)),
                                                     frame(i)))
                if spin.wait_for(lambda: len(seen) > 0, 0.1):
                    break
        finally:
            spin.stop()
    finally:
        intra_process.set_enabled(True)
    assert seen and all(isinstance(m, Image) for _, m in seen)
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
    pub = intra_process.publisher(cam, cam.create_publisher(
        PolygonStamped, 'camera_a/marker', RESULT_QOS))
    viewer = Node('viewer', namespace='/polled_test', context=ros_context)
    assert intra_process.has_local_publisher(viewer, 'camera_a/marker')
    assert not intra_process.has_local_publisher(viewer, 'camera_b/marker')
    got = []
    handle = intra_process.subscribe_polled(
        viewer, 'camera_a/marker', RESULT_QOS,
        lambda obj, t: got.append((obj, t, threading.current_thread().name)), depth=3)
    t0 = time.monotonic()
    for i in range(5):
        pub.publish(intra_process.LocalMarker(Header(stamp=ns_to_stamp(i + 1)), None))
    assert got == [] and pub.dds == 0 and handle.dropped == 2
    assert handle.drain() == 3
    assert [stamp_to_ns(o.header.stamp) for o, _, _ in got] == [3, 4, 5]
    assert all(t0 <= t <= time.monotonic() for _, t, _ in got)
    assert {name for _, _, name in got} == {threading.current_thread().name}
    intra_process.unsubscribe(viewer, handle)
    pub.publish(intra_process.LocalMarker(Header(stamp=ns_to_stamp(9)), None))
    assert handle.drain() == 0 and pub.dds == 1    # nobody in-process: DDS
    # notify: on the publisher's thread after each hand-over, once the DDS publish is done
    # (a DDS subscriber is not kept waiting for the one polled).
    dds_sub = cam.create_subscription(PolygonStamped, 'camera_a/marker', lambda m: None,
                                      RESULT_QOS)
    end = time.monotonic() + 5.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    heard = []
    notified = intra_process.subscribe_polled(
        viewer, 'camera_a/marker', RESULT_QOS, lambda obj, t: None,
        notify=lambda: heard.append((pub.dds, len(notified.queue))))
    pub.publish(intra_process.LocalMarker(Header(stamp=ns_to_stamp(10)), None))
    assert heard == [(2, 1)]                       # after the DDS publish, queued already
    cam.destroy_subscription(dds_sub)
    viewer.destroy_node()
    cam.destroy_node()
