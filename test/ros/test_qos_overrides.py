"""rclpy's QoS override parameters on the image and result publishers (issue #21 item 5):
``qos_overrides./<topic>.publisher.<policy>`` changes that endpoint as the ROS graph sees it,
in another process and through the in-process publisher wrapper, and nothing else."""

import subprocess
import sys

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.ros.qos import RESULT_QOS

OVERRIDE = 'qos_overrides./stewart/leg_lengths.publisher.reliability'


def endpoints(probe, spin, topic, kind='publishers', timeout=30.0):
    get = getattr(probe, f'get_{kind}_info_by_topic')
    spin.wait_for(lambda: [i for i in get(topic) if i.node_name == 'inverse_kinematics'],
                  timeout)
    return [i for i in get(topic) if i.node_name == 'inverse_kinematics']


def ik_process(*ros_args):
    return subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.inverse_kinematics',
                             '--ros-args', *ros_args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_qos_override_changes_the_leg_lengths_endpoint_in_the_graph_and_only_it(
        ros_context):
    probe = Node('qos_probe', context=ros_context)
    spin = Spinner(ros_context, [probe])
    try:
        for args, expected in ((['-p', f'{OVERRIDE}:=best_effort'],
                                ReliabilityPolicy.BEST_EFFORT),
                               ([], ReliabilityPolicy.RELIABLE)):
            proc = ik_process(*args)
            try:
                legs = endpoints(probe, spin, '/stewart/leg_lengths')
                assert legs, proc.stderr.read() if proc.poll() is not None else 'no publisher'
                assert legs[0].qos_profile.reliability == expected, args
                array = endpoints(probe, spin, '/stewart/leg_lengths/array')
                pose = endpoints(probe, spin, '/stewart/pose', 'subscriptions')
                assert array[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
                assert pose[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
            finally:
                proc.terminate()
                proc.communicate(timeout=20)
            spin.wait_for(lambda: not probe.get_publishers_info_by_topic(
                '/stewart/leg_lengths'), 10.0)
    finally:
        spin.stop()


def test_overrides_reach_the_in_process_publishers_and_leave_shared_profiles_alone(
        ros_context):
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    ik = InverseKinematicsNode(context=ros_context, parameter_overrides=[
        Parameter(OVERRIDE, value='best_effort')])
    det = MarkerDetectorNode(context=ros_context, parameter_overrides=[
        Parameter('cameras', value=['camera_a']),
        Parameter('qos_overrides./stewart/camera_a/marker.publisher.depth', value=7)])
    try:
        assert ik.legs_pub.qos.reliability == ReliabilityPolicy.BEST_EFFORT
        assert ik.legs_pub.publisher.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert det.marker_pub['camera_a'].qos.depth == 7
        # rclpy writes overrides into the profile it is given: the shared one is unchanged,
        # and so are the endpoints created from it.
        assert RESULT_QOS.reliability == ReliabilityPolicy.RELIABLE and RESULT_QOS.depth == 2
        assert ik.array_pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        assert det.centroid_pub['camera_a'].qos_profile.depth == 2
        assert ik.get_parameter(OVERRIDE).value == 'best_effort'
    finally:
        ik.destroy_node()
        det.destroy_node()
