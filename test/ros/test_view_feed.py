"""The viewer's inputs (stewart_vision.ros.view_feed): a topic is a DDS subscription until an
in-process publisher of it exists, then a polled hand-over (no DDS subscription of its own),
and back; the callback gets the same item either way; what was handed over before a switch
is delivered, not lost; an input not wanted is not subscribed."""

import time

import numpy as np
from geometry_msgs.msg import PolygonStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header

from stewart_vision.ros import intra_process, topics
from stewart_vision.ros.conversions import corners_to_polygon, ns_to_stamp, stamp_to_ns
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.view_feed import Feed

NS = '/feed_test'
CORNERS = np.array([[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]])


def test_a_topic_switches_between_dds_and_polled_and_keeps_its_items(ros_context):
    viewer = Node('viewer', namespace=NS, context=ros_context)
    got = []
    wanted = {'on': True}
    feed = Feed(viewer)
    feed.add('marker', topics.MARKER, 'camera_a/marker', RESULT_QOS,
             lambda item, now: got.append((item, now)), wanted=lambda: wanted['on'])
    subscribed = lambda: '/feed_test/camera_a/marker' in {  # noqa: E731
        s.topic_name for s in viewer.subscriptions}
    assert feed.mode('marker') == 'dds' and subscribed()
    # Through DDS: a plain publisher in this process.
    far = Node('far', namespace=NS, context=ros_context)
    dds_pub = far.create_publisher(PolygonStamped, 'camera_a/marker', RESULT_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(viewer)
    end = time.monotonic() + 10.0
    while dds_pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    dds_pub.publish(corners_to_polygon(CORNERS, Header(stamp=ns_to_stamp(1))))
    while not got and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    ex.remove_node(viewer)
    ex.shutdown()
    assert got, 'nothing came through DDS'
    item, now = got.pop()
    assert isinstance(item, topics.MarkerCorners) and now is None
    np.testing.assert_array_equal(item.corners, CORNERS)
    # An in-process publisher appears: polled, no DDS subscription of the viewer's own.
    near = Node('near', namespace=NS, context=ros_context)
    pub = topics.publisher(near, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    feed.update()
    assert feed.mode('marker') == 'polled' and not subscribed()
    t0 = time.monotonic()
    pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(2)), CORNERS))
    assert got == []                              # nothing until polled
    feed.poll()
    (item, now), = got
    assert isinstance(item, topics.MarkerCorners) and t0 <= now <= time.monotonic()
    np.testing.assert_array_equal(item.corners, CORNERS)
    got.clear()
    # The publisher goes: back to DDS, and the hand-over made before the switch arrives.
    pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(3)), None))
    intra_process.hub(ros_context).forget_node(near)
    feed.update()
    assert feed.mode('marker') == 'dds' and subscribed()
    assert [stamp_to_ns(i.header.stamp) for i, _ in got] == [3] and got[0][0].corners is None
    # Not wanted: no subscription at all.
    wanted['on'] = False
    feed.update()
    assert feed.mode('marker') is None and not subscribed()
    feed.close()
    for node in (viewer, far, near):
        node.destroy_node()


def test_a_polled_input_is_drained_on_one_thread_at_a_time(ros_context):
    """The worker drains in poll() while the executor's update() releases the same polled
    handle: the second drain waits, so no callback runs while another is running."""
    import threading
    ns = '/feed_threads_test'
    viewer = Node('viewer', namespace=ns, context=ros_context)
    near = Node('near', namespace=ns, context=ros_context)
    pub = topics.publisher(near, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    inside, go = threading.Event(), threading.Event()
    running, overlap = [0], []

    def callback(item, now):
        running[0] += 1
        overlap.append(running[0])
        if not inside.is_set():
            inside.set()
            go.wait(2.0)
        running[0] -= 1
    wanted = {'on': True}
    feed = Feed(viewer)
    feed.add('marker', topics.MARKER, 'camera_a/marker', RESULT_QOS, callback,
             wanted=lambda: wanted['on'])
    assert feed.mode('marker') == 'polled'
    for i in range(3):
        pub.publish(topics.MarkerCorners(Header(stamp=ns_to_stamp(i + 1)), None))
    worker = threading.Thread(target=feed.poll)
    worker.start()
    assert inside.wait(2.0)          # the worker is inside the first item's callback
    wanted['on'] = False
    switch = threading.Thread(target=feed.update)
    switch.start()
    switch.join(0.3)
    go.set()
    worker.join(2.0)
    switch.join(2.0)
    assert overlap == [1, 1, 1]
    assert feed.mode('marker') is None
    for node in (viewer, near):
        node.destroy_node()


def test_an_item_handed_over_before_a_switch_to_dds_is_not_delivered_again(ros_context):
    """A set handed over while polled and then also arriving through the new DDS
    subscription (the publisher sent it both ways during the switch) is delivered once."""
    ns = '/feed_twice_test'
    viewer = Node('viewer', namespace=ns, context=ros_context)
    near = Node('near', namespace=ns, context=ros_context)
    far = Node('far', namespace=ns, context=ros_context)
    pub = topics.publisher(near, topics.MARKER, 'camera_a/marker', RESULT_QOS)
    dds_pub = far.create_publisher(PolygonStamped, 'camera_a/marker', RESULT_QOS)
    got = []
    feed = Feed(viewer)
    feed.add('marker', topics.MARKER, 'camera_a/marker', RESULT_QOS,
             lambda item, now: got.append(stamp_to_ns(item.header.stamp)))
    assert feed.mode('marker') == 'polled'
    header = Header(stamp=ns_to_stamp(5), frame_id='camera_a_optical_frame')
    pub.publish(topics.MarkerCorners(header, CORNERS))
    intra_process.hub(ros_context).forget_node(near)
    feed.update()                    # to DDS; what was handed over is drained
    assert feed.mode('marker') == 'dds' and got == [5]
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(viewer)
    end = time.monotonic() + 10.0
    while dds_pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    dds_pub.publish(corners_to_polygon(CORNERS, header))          # the same set's DDS copy
    dds_pub.publish(corners_to_polygon(CORNERS, Header(stamp=ns_to_stamp(6),
                                                       frame_id='camera_a_optical_frame')))
    while got[-1] != 6 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    ex.remove_node(viewer)
    ex.shutdown()
    assert got == [5, 6]
    feed.close()
    for node in (viewer, far, near):
        node.destroy_node()
