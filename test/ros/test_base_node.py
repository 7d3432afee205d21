"""BaseNode: no QoS event waitable per endpoint, and what those handlers would have logged (an
incompatible QoS or type in the graph) as a WARN diagnostic instead, judged by rclpy's own
``qos_check_compatible`` and graph queries of a second, plain rclpy node."""

import time

import pytest

from ros_helpers import Spinner


def _warned(spin, node, timeout_s=5.0):
    """The node's qos status once it is a WARN (the graph re-checked each poll), else the
    last status seen."""
    from stewart_vision.monitoring.status import WARN
    seen = []

    def warned():
        # a clock 1000 s further each call: every call is a fresh check of the graph
        seen.append(node.qos_status(now_s=time.monotonic() + 1e3 * (len(seen) + 1)))
        return seen[-1].level == WARN
    spin.wait_for(warned, timeout_s)
    return seen[-1]


def _detector(ros_context):
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    return MarkerDetectorNode(context=ros_context, namespace='/qos_test')


def test_no_event_waitable_per_endpoint(ros_context):
    """A stock rclpy node with the detector's endpoints carries two event waitables per
    endpoint (what each executor wake re-adds to its wait set); the detector carries none."""
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    det = _detector(ros_context)
    try:
        endpoints = len(list(det.publishers)) + len(list(det.subscriptions))
        assert endpoints >= 16
        stock = Node('stock', context=ros_context, namespace='/qos_test')
        for i in range(4):
            stock.create_publisher(Image, f'p{i}', 1)
            stock.create_subscription(Image, f's{i}', lambda m: None, 1)
        stock_extra = len(list(stock.waitables))
        bare = Node('bare', context=ros_context, namespace='/qos_test')
        assert stock_extra - len(list(bare.waitables)) == 16    # 2 per endpoint
        # the bare node's two are its own /parameter_events publisher's; BaseNode has none
        assert len(list(bare.waitables)) == 2
        assert len(list(det.waitables)) == 0
        stock.destroy_node()
        bare.destroy_node()
    finally:
        det.destroy_node()


def test_incompatible_qos_is_a_warn_naming_topic_node_and_policy(ros_context):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from sensor_msgs.msg import Image
    from stewart_vision.monitoring.status import OK, WARN
    det = _detector(ros_context)
    other = Node('user_tool', context=ros_context, namespace='/qos_test')
    spin = Spinner(ros_context, [det, other])
    try:
        assert spin.wait_for(
            lambda: det.qos_status(now_s=time.monotonic() + 10).level == OK, 5.0)
        # A subscriber requesting RELIABLE from the detector's best-effort overlay stream
        # (the classic image viewer mistake): nothing passes between them.
        reliable = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        other.create_subscription(Image, '/qos_test/camera_a/marker_overlay', lambda m: None,
                                  reliable)
        status = _warned(spin, det)
        assert status.level == WARN, status
        assert '/qos_test/camera_a/marker_overlay' in status.message
        assert '/qos_test/user_tool' in status.message
        assert 'requests incompatible QoS' in status.message
        assert 'best effort publisher and reliable subscription' in status.message.lower()
        assert 'liveliness' not in status.message.lower()   # like-for-like profiles only
        # rclpy's own verdict on the same pair agrees
        from rclpy.qos import QoSCompatibility, qos_check_compatible
        overlay = det.overlay_pub['camera_a'].qos_profile
        assert qos_check_compatible(overlay, reliable)[0] == QoSCompatibility.ERROR
        # a second one, on the subscribing side: a transient-local subscription would need
        # a publisher that keeps its samples; the estimator's camera_pose is such a one.
        from stewart_vision.ros.pose_estimator import PoseEstimatorNode
        from geometry_msgs.msg import PoseStamped
        est = PoseEstimatorNode(context=ros_context, namespace='/qos_test')
        volatile = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        other.create_publisher(PoseStamped, '/qos_test/camera_b/camera_pose', volatile)
        status = _warned(spin, est)
        assert status.level == WARN, status
        assert '/qos_test/camera_b/camera_pose' in status.message
        assert 'offers incompatible QoS' in status.message
        assert 'volatile publisher and transient local subscription' in status.message.lower()
        est.destroy_node()
    finally:
        spin.stop()


def test_other_type_on_a_topic_is_a_warn_and_diagnostics_carry_it(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from std_msgs.msg import String
    from stewart_vision.monitoring.status import WARN
    import rclpy
    from rclpy.context import Context
    det = _detector(ros_context)
    ctx2 = Context()     # another participant (DDS refuses two types on a topic in one)
    rclpy.init(context=ctx2)
    other = Node('wrong_type', context=ctx2, namespace='/qos_test')
    other.create_publisher(String, '/qos_test/camera_c/image_raw', 1)
    got = []
    other.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
    spin = Spinner(ros_context, [det])
    spin2 = Spinner(ctx2, [other])
    try:
        def found():
            for arr in list(got):
                for s in arr.status:
                    if s.name == 'marker_detector: qos' and s.level == bytes([WARN]):
                        return s
            return None
        assert spin.wait_for(lambda: found() is not None, 8.0)
        s = found()
        assert '/qos_test/camera_c/image_raw' in s.message
        assert 'std_msgs/msg/String' in s.message and 'sensor_msgs/msg/Image' in s.message
    finally:
        spin.stop()
        spin2.stop()
        rclpy.try_shutdown(context=ctx2)


@pytest.mark.parametrize('kind', ['publisher', 'subscription'])
def test_destroyed_endpoints_are_forgotten(ros_context, kind):
    from std_msgs.msg import String
    from stewart_vision.ros.base_node import BaseNode
    node = BaseNode('forget', context=ros_context, namespace='/qos_test')
    try:
        n0 = len(node._endpoints)
        if kind == 'publisher':
            e = node.create_publisher(String, 'x', 1)
            assert len(node._endpoints) == n0 + 1
            node.destroy_publisher(e)
        else:
            e = node.create_subscription(String, 'x', lambda m: None, 1)
            assert len(node._endpoints) == n0 + 1
            node.destroy_subscription(e)
        assert len(node._endpoints) == n0
    finally:
        node.destroy_node()


def test_the_warn_ends_with_the_endpoint_and_an_unchanged_graph_reads_no_profiles(
        ros_context):
    """Counting a topic's endpoints is cheaper than reading their profiles: a check of an
    unchanged graph counts and reads nothing more, a new or gone endpoint is read at once."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from stewart_vision.monitoring.status import OK, WARN
    det = _detector(ros_context)
    other = Node('user_tool2', context=ros_context, namespace='/qos_test')
    spin = Spinner(ros_context, [det, other])
    reads = []
    real = det.get_subscriptions_info_by_topic
    det.get_subscriptions_info_by_topic = lambda t: (reads.append(t), real(t))[1]
    try:
        assert spin.wait_for(lambda: not det.qos_problems(), 5.0)
        reads.clear()
        assert det.qos_problems() == [] and reads == []          # nothing changed
        reliable = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        sub = other.create_subscription(Image, '/qos_test/camera_a/marker_overlay',
                                        lambda m: None, reliable)
        status = _warned(spin, det)
        assert status.level == WARN and 'marker_overlay' in status.message
        assert '/qos_test/camera_a/marker_overlay' in reads      # the changed topic was read
        reads.clear()
        assert det.qos_problems() and reads == []                # and kept while unchanged
        other.destroy_subscription(sub)
        assert spin.wait_for(lambda: det.qos_status(
            now_s=time.monotonic() + 1e4).level == OK, 5.0)
    finally:
        spin.stop()
        det.destroy_node()
