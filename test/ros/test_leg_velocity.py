"""leg_lengths' velocity over DDS: the IK pairs a pose with the twist of exactly its stamp and
frame, or publishes no velocity (never another set's twist)."""

import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from ros_helpers import Spinner
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.ros.conversions import ns_to_stamp, pose_to_msg, stamp_to_ns
from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
from stewart_vision.ros.qos import RESULT_QOS

V, W = np.array([0.02, -0.01, 0.015]), np.array([0.1, -0.2, 0.3])


class Source(Node):
    def __init__(self, context):
        super().__init__('velocity_source', namespace='/stewart', context=context)
        self.pose_pub = self.create_publisher(PoseStamped, 'pose', RESULT_QOS)
        self.twist_pub = self.create_publisher(TwistStamped, 'twist', RESULT_QOS)
        self.legs = []
        self.create_subscription(JointState, 'leg_lengths', self.legs.append, 10)

    def twist(self, stamp_ns, frame='base_link'):
        msg = TwistStamped()
        msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp_ns), frame
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) = V.tolist()
        (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = W.tolist()
        self.twist_pub.publish(msg)

    def pose(self, pose, stamp_ns):
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp_ns), 'base_link'
        msg.pose = pose_to_msg(pose)
        self.pose_pub.publish(msg)


def finite_difference_rates(platform, pose, h=1e-5):
    def moved(t):
        rot = Rotation.from_rotvec(W * t).as_matrix() @ pose.rotation
        return Pose.from_matrix(rot, pose.position + V * t)
    return (inverse_kinematics(platform, moved(h)).extensions_m[0]
            - inverse_kinematics(platform, moved(-h)).extensions_m[0]) / (2 * h)


def test_the_ik_pairs_a_pose_with_its_own_stamps_twist_or_gives_no_velocity(ros_context):
    platform = load_platform()
    pose = Pose.from_rpy(0.003, -0.002, platform.home_height_m + 0.004, 0.02, -0.01, 0.015)
    ik = InverseKinematicsNode(context=ros_context)
    src = Source(ros_context)
    spin = Spinner(ros_context, [ik, src])

    def legs_for(stamp_ns):
        spin.wait_for(lambda: any(stamp_to_ns(m.header.stamp) == stamp_ns for m in src.legs),
                      5.0)
        return next(m for m in src.legs if stamp_to_ns(m.header.stamp) == stamp_ns)
    try:
        assert spin.wait_for(lambda: src.pose_pub.get_subscription_count() > 0
                             and src.twist_pub.get_subscription_count() > 0, 10.0)
        time.sleep(0.3)
        src.twist(1_000_000_000)                    # its own twist, published first
        time.sleep(0.1)
        src.pose(pose, 1_000_000_000)
        msg = legs_for(1_000_000_000)
        assert len(msg.velocity) == 6
        assert np.abs(np.array(msg.velocity) - finite_difference_rates(platform, pose)).max() \
            < 1e-9
        src.pose(pose, 1_100_000_000)               # no twist for this stamp
        src.twist(1_150_000_000)                    # another set's twist
        time.sleep(0.1)
        src.pose(pose, 1_200_000_000)
        src.twist(1_300_000_000, frame='camera_a_optical_frame')   # the stamp, another frame
        time.sleep(0.1)
        src.pose(pose, 1_300_000_000)
        for stamp in (1_100_000_000, 1_200_000_000, 1_300_000_000):
            msg = legs_for(stamp)
            assert list(msg.velocity) == [], stamp
            assert np.allclose(msg.position, inverse_kinematics(platform, pose).extensions_m[0],
                               atol=1e-12)
        assert ik.with_velocity == 1 and ik.published == 4
    finally:
        spin.stop()
