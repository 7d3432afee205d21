"""Faults at the inverse kinematics (issue 10): no poses, and poses it must not trust.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import time

import numpy as np
from geometry_msgs.msg import PoseStamped

from fault_probe import DETECT_S, ERROR, Probe, wait_level
from ros_helpers import Spinner
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import LEG_NAMES, load_platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.ros.conversions import msg_to_pose, ns_to_stamp, pose_to_msg, stamp_to_ns
from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode


# --- diagnostics that tell the truth -------------------------------------------------------------
def test_ik_without_poses_is_an_error_not_publishing(ros_context):
    """Before: the IK said "publishing" with nothing to publish (its status was the last
    problem, and there was none)."""
    node = InverseKinematicsNode(context=ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    try:
        t0 = time.monotonic()
        dt = wait_level(spin, probe, 'inverse_kinematics', ERROR, t0)
        assert dt is not None and dt <= DETECT_S
        assert 'no leg lengths published' in probe.status('inverse_kinematics').message
        assert probe.legs == []
    finally:
        spin.stop()


# --- the IK trusts any pose ----------------------------------------------------------------
def pose_msg(platform, stamp_ns=1_000_000_000, frame='base_link', scale=1.0):
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp_ns), frame
    msg.pose = pose_to_msg(Pose.from_rpy(0.002, -0.001, platform.home_height_m + 0.003,
                                         0.01, 0.02, -0.01))
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = o.x * scale, o.y * scale, o.z * scale, o.w * scale
    return msg


def test_ik_refuses_zero_stamps_foreign_frames_and_non_unit_quaternions(ros_context):
    """The fault, on the raw path the node took: a quaternion scaled by 1.001 became a Pose
    without complaint (silently normalised) and then legs; stamp and frame were never looked
    at. Now each is refused with an ERROR within 1 s and nothing is published."""
    platform = load_platform()
    off = pose_msg(platform, scale=1.001)
    assert msg_to_pose(off.pose) is not None          # silently normalised before
    node = InverseKinematicsNode(context=ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    bad = [('stamp', pose_msg(platform, stamp_ns=0)),
           ('base frame', pose_msg(platform, frame='camera_a_optical_frame')),
           ('not unit', pose_msg(platform, scale=1.001)),
           ('not unit', pose_msg(platform, scale=1.0 + 3e-6)),
           ('not unit', pose_msg(platform, scale=0.0))]
    try:
        good = pose_msg(platform)
        spin.wait_for(lambda: probe.pose_pub.get_subscription_count() > 0, 5.0)
        probe.pose_pub.publish(good)
        assert spin.wait_for(lambda: probe.legs, 5.0)
        truth = inverse_kinematics(platform, msg_to_pose(good.pose)).extensions_m[0]
        assert np.allclose(probe.legs[-1][1].position, truth, atol=1e-12)
        for i, (why, msg) in enumerate(bad):
            n = len(probe.legs)
            t0 = time.monotonic()
            deadline = t0 + DETECT_S
            while time.monotonic() < deadline and not probe.first_level(
                    'inverse_kinematics', ERROR, t0):
                probe.pose_pub.publish(msg)
                time.sleep(0.1)
            dt = probe.first_level('inverse_kinematics', ERROR, t0)
            assert dt is not None and dt <= DETECT_S, why
            assert why in probe.status('inverse_kinematics').message
            time.sleep(0.2)
            assert len(probe.legs) == n, f'{why}: legs published'
        good.header.stamp = ns_to_stamp(2_000_000_000)
        n = len(probe.legs)
        probe.pose_pub.publish(good)                                 # recovery
        assert spin.wait_for(lambda: len(probe.legs) > n, 3.0)
        assert stamp_to_ns(probe.legs[-1][1].header.stamp) == 2_000_000_000
        assert list(probe.legs[-1][1].name) == list(LEG_NAMES)
    finally:
        spin.stop()
