"""The estimator node's time policy through DDS: bad stamps are refused with a diagnostic and
nothing fused from them; a clock jump back resets the synchroniser and fusing resumes at once.

A driver node plays /clock (sim time), the cameras' camera_info and camera_pose, and marker
polygons projected from a known plate pose (the independent truth)."""

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo

from ros_helpers import Spinner
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.estimation.types import synthetic_measurements
from stewart_vision.geometry.platform import load_platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.ros.conversions import camera_info_msg, ns_to_stamp, pose_to_msg, stamp_to_ns
from stewart_vision.ros.pose_estimator import PoseEstimatorNode
from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS

MS = 1_000_000


class Driver(Node):
    def __init__(self, context):
        super().__init__('time_policy_driver', context=context)
        self.platform = load_platform()
        self.cameras = nominal_cameras(self.platform, 320, 240)
        self.pose = Pose.from_rpy(*(self.platform.home_pose.position + [0.003, -0.002, 0.004]),
                                  0.02, -0.01, 0.015)
        meas = synthetic_measurements(self.platform, self.cameras, self.pose)
        self.corners = {c: m.corners for c, m in meas.items()}
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.marker_pub, self.info_pub = {}, {}
        for cam, model in self.cameras.items():
            self.marker_pub[cam] = self.create_publisher(PolygonStamped, f'/stewart/{cam}/marker',
                                                         RESULT_QOS)
            self.info_pub[cam] = self.create_publisher(CameraInfo, f'/stewart/{cam}/camera_info',
                                                       SENSOR_QOS)
            pose_pub = self.create_publisher(PoseStamped, f'/stewart/{cam}/camera_pose',
                                             LATCHED_QOS)
            msg = PoseStamped()
            msg.header.frame_id = 'base_link'
            msg.pose = pose_to_msg(model.pose)
            pose_pub.publish(msg)
        self.poses, self.diag = [], []
        self.create_subscription(PoseStamped, '/stewart/pose', self.poses.append, 10)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.append((time.monotonic(), m)), 50)

    def frame_set(self, clock_ns, stamp_ns=None):
        """/clock at clock_ns, then the three markers stamped stamp_ns (default: clock_ns)."""
        self.clock_pub.publish(Clock(clock=ns_to_stamp(clock_ns)))
        time.sleep(0.01)
        stamp = ns_to_stamp(clock_ns if stamp_ns is None else stamp_ns)
        for cam, corners in self.corners.items():
            info = camera_info_msg(self.cameras[cam], None or PoseStamped().header)
            info.header.stamp = stamp
            self.info_pub[cam].publish(info)
            poly = PolygonStamped()
            poly.header.stamp, poly.header.frame_id = stamp, f'{cam}_optical_frame'
            poly.polygon.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in corners]
            self.marker_pub[cam].publish(poly)
        time.sleep(0.03)

    def sync_status(self, since):
        return [s for t, a in self.diag if t >= since for s in a.status
                if s.name == 'pose_estimator: sync']


def run(ros_context, steps):
    driver = Driver(ros_context)
    node = PoseEstimatorNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True)])
    spin = Spinner(ros_context, [node, driver])
    try:
        return driver, node, steps(driver, spin)
    finally:
        spin.stop()


def stamps(poses):
    return [stamp_to_ns(p.header.stamp) for p in poses]


def test_future_zero_and_backward_stamps_are_refused_and_real_sets_go_on(ros_context):
    def steps(driver, spin):
        t = 20_000 * MS
        for _ in range(30):                      # camera_info and camera_pose arrive first
            driver.frame_set(t)
            t += 100 * MS
            if driver.poses:
                break
        assert driver.poses, 'no pose from good frame sets'
        marks = {}
        bad = (('future', t + 8_000 * MS), ('zero', 0), ('backwards', t - 5_000 * MS))
        for name, stamp in bad:
            marks[name] = time.monotonic()
            n = len(driver.poses)
            driver.frame_set(t, stamp)
            spin.wait_for(lambda: False, 0.4)
            assert len(driver.poses) == n, f'a pose was published from {name} stamps'
            t += 100 * MS
            driver.frame_set(t)                  # the next real set is fused at once
            assert spin.wait_for(lambda: len(driver.poses) > n, 2.0), f'blocked after {name}'
            t += 100 * MS
        spin.wait_for(lambda: False, 0.5)
        return marks

    driver, node, marks = run(ros_context, steps)
    assert all(s < 30_000 * MS for s in stamps(driver.poses)), 'a future stamp was published'
    for name, words in (('future', 'ahead of the clock'), ('zero', 'zero stamp'),
                        ('backwards', 'not newer')):
        seen = driver.sync_status(marks[name])
        assert any(s.level == b'\x02' and words in s.message for s in seen), \
            (name, [s.message for s in seen])
    st = node.sync.stats
    assert st.future_stamps >= 3 and st.zero_stamps >= 3 and st.backwards_stamps >= 3


def test_a_clock_jump_back_resets_the_synchroniser_and_fusing_resumes_at_once(ros_context):
    def steps(driver, spin):
        t = 15_000 * MS
        for _ in range(40):
            driver.frame_set(t)
            t += 100 * MS
        n = len(driver.poses)
        assert n >= 10
        jumped = time.monotonic()
        t = 1_000 * MS                           # sim restart: 14 s back
        for _ in range(5):
            driver.frame_set(t)
            t += 100 * MS
        assert spin.wait_for(lambda: len(driver.poses) >= n + 4, 2.0), \
            'fusing did not resume at once after the clock jumped back'
        spin.wait_for(lambda: False, 0.5)
        return jumped

    driver, node, jumped = run(ros_context, steps)
    after = [s for s in stamps(driver.poses) if s < 2_000 * MS]
    assert len(after) >= 4
    seen = driver.sync_status(jumped)
    assert any('clock jumped back' in s.message for s in seen), [s.message for s in seen]
    assert node.sync.stats.clock_resets >= 1
    # The poses after the jump are the projected truth.
    last = driver.poses[-1].pose.position
    assert np.allclose([last.x, last.y, last.z], driver.pose.position, atol=1e-6)


# --- rolling-shutter parameters -------------------------------------------------------------
@pytest.mark.parametrize('readout, row, message', [
    ([0.01, 0.02], 'first', 'one entry per camera'),
    ([0.01, -0.02, 0.0], 'first', 'below its minimum'),
    ([0.01, float('inf'), 0.0], 'first', 'finite'),
    ([0.01, 0.01, 0.01], 'top', 'not one of'),
])
def test_bad_rolling_shutter_parameters_are_refused_at_start_and_at_run_time(
        ros_context, readout, row, message):
    from rclpy.parameter import Parameter
    from stewart_vision.ros.params import ParameterError
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    with pytest.raises((ValueError, ParameterError), match=message):
        PoseEstimatorNode(context=ros_context, parameter_overrides=[
            Parameter('readout_s', value=readout), Parameter('stamp_row', value=row)])
    node = PoseEstimatorNode(context=ros_context)
    try:
        result = node.set_parameters_atomically([Parameter('readout_s', value=readout),
                                                 Parameter('stamp_row', value=row)])
        assert not result.successful and message.split()[0] in result.reason, result
        assert node.p['readout_s'] == [0.0, 0.0, 0.0] and node.p['stamp_row'] == 'first'
        good = node.set_parameters([Parameter('readout_s', value=[0.02, 0.02, 0.03])])
        assert good[0].successful and node.p['readout_s'] == [0.02, 0.02, 0.03]
    finally:
        node.destroy_node()
