"""Faults at the pose estimator (issue 10): a bad camera_info is refused. Its time policy
(future stamps, clock jumps: issue 10 items 2 and 3) is tested in
test_estimator_time_policy.py.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import time

from std_msgs.msg import Header

from fault_probe import camera
from stewart_vision.ros.conversions import camera_info_msg


def test_the_estimator_refuses_a_bad_camera_info_and_says_so(ros_context):
    """The estimator takes a camera_info only when camera_info_problem accepts it: a NaN in D
    is refused (WARN on its sync status), the last good one stays in use."""
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    node = PoseEstimatorNode(context=ros_context)
    try:
        cam = camera('camera_a')
        good = camera_info_msg(cam, Header())
        node._on_info('camera_a', good)
        assert node.infos['camera_a'] is good
        bad = camera_info_msg(cam, Header())
        bad.d = [float('nan'), 0.0, 0.0, 0.0, 0.0]
        node._on_info('camera_a', bad)
        assert node.infos['camera_a'] is good
        status = node._sync_status(time.monotonic())
        assert status.values['camera_info_refused'] == 1
        # No markers have come yet, so the status is ERROR for the silent cameras; the refusal
        # shows once they report.
        node.sync.stats.last_seen_ns.update({c: node.get_clock().now().nanoseconds
                                             for c in node.cameras})
        status = node._sync_status(time.monotonic())
        assert 'camera_info of camera_a refused' in status.message, status.message
    finally:
        node.destroy_node()
