"""Simulation node: steps the MuJoCo platform, publishes /clock and ground truth.

Publishes ``/clock`` (rosgraph_msgs/Clock), ``ground_truth/pose`` (geometry_msgs/PoseStamped,
base frame, m) and ``ground_truth/leg_lengths`` (sensor_msgs/JointState, leg_1..leg_6
extensions in m) at ``frame_rate_hz`` of sim time; every ground-truth pose is also the frame
trigger for the MuJoCo cameras with ``trigger: sync``, so the three cameras of a frame set
share one exact stamp. At every physics tick it also publishes ``ground_truth/pose_tick``
(PoseStamped) and ``ground_truth/twist`` (geometry_msgs/TwistStamped: the plate's linear and
angular velocity in base_link axes, m/s and rad/s): free-running cameras interpolate the
plate state at their own capture times in the ticks, and so can anyone who compares a result
with the ground truth at its stamp.
Subscribes ``leg_commands`` (std_msgs/Float64MultiArray, six extensions in m) in ``command``
mode.
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.ros.conversions import ns_to_stamp, pose_to_msg
from stewart_vision.monitoring.status import (ERROR, WARN, FrequencyStatus, Status,
                                              worst)
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.parameter_spec import Param
from stewart_vision.ros.shared_params import PLATFORM_FILE
from stewart_vision.geometry.platform import LEG_NAMES, load_platform

# Per-tick ground truth: reliable and deep enough that a camera busy rendering loses no tick.
TICK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.RELIABLE)
SPECS = (
    PLATFORM_FILE,
    Param('mode', 'demo', 'demo: follow a smooth multi-axis trajectory; command: follow '
          'leg_commands; hold: stay at home', choices=('demo', 'command', 'hold')),
    Param('frame_rate_hz', 10.0, 'Ground-truth and camera-trigger rate in sim time',
          min_value=0.1, max_value=200.0, unit='Hz'),
    Param('tick_rate_hz', 100.0, 'Physics ticks per wall-clock second (each publishes /clock)',
          min_value=1.0, max_value=1000.0, unit='Hz'),
    Param('real_time_factor', 1.0, 'Sim seconds per wall second', min_value=0.01,
          max_value=10.0),
    Param('demo_fraction', 0.8, 'Demo amplitude as a fraction of the motion envelope',
          min_value=0.0, max_value=1.0),
    Param('start_time_s', 1.0, 'Sim time at start (> 0 so stamps are never zero)',
          min_value=0.0, unit='s'),
)
SUMMARY = 'sim: MuJoCo simulation of the Stewart platform (publishes /clock and ground truth).'


class SimNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('sim', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        from stewart_vision.sim.simulation import PlatformSimulation, demo_pose
        self._demo_pose = demo_pose
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        # Physics only: no renderer, tiny framebuffer.
        self.sim = PlatformSimulation(self.platform, 16, 12)
        self._t0 = float(self.p['start_time_s'])
        if self.p['mode'] == 'demo':
            self.sim.set_pose(demo_pose(self.platform, 0.0, self.p['demo_fraction']))
        self._command = inverse_kinematics(self.platform, self.sim.plate_pose()).extensions_m[0]
        self._command_ok = True
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.pose_pub = self.create_publisher(PoseStamped, 'ground_truth/pose', RESULT_QOS)
        self.legs_pub = self.create_publisher(JointState, 'ground_truth/leg_lengths', RESULT_QOS)
        self.tick_pub = self.create_publisher(PoseStamped, 'ground_truth/pose_tick', TICK_QOS)
        self.twist_pub = self.create_publisher(TwistStamped, 'ground_truth/twist', TICK_QOS)
        self.create_subscription(Float64MultiArray, 'leg_commands', self._on_command, RESULT_QOS)
        self._frame_period = 1.0 / self.p['frame_rate_hz']
        self._next_frame = 0.0
        self.timer = self.create_timer(1.0 / self.p['tick_rate_hz'], self._tick)
        # Ground-truth frames per wall second: frame_rate_hz x real_time_factor, at most one
        # per physics tick.
        self.frame_rate = FrequencyStatus(min(self.p['frame_rate_hz'] * self.p['real_time_factor'],
                                              self.p['tick_rate_hz']))
        self.diagnostics = Updater(self)
        self.diagnostics.add('simulation', self._status)
        self.get_logger().info(f'sim in {self.p["mode"]} mode, frames at '
                               f'{self.p["frame_rate_hz"]:g} Hz of sim time')

    def _on_command(self, msg: Float64MultiArray) -> None:
        values = np.asarray(msg.data, dtype=float)
        if values.shape != (6,) or not np.all(np.isfinite(values)):
            self._command_ok = False
            self.get_logger().warning(f'ignored leg_commands: need 6 finite values in m, got '
                                      f'{list(values)}', throttle_duration_sec=5.0)
            return
        self._command_ok = self.sim.set_leg_targets(values) if self.p['mode'] == 'command' \
            else True
        self._command = values

    def _tick(self) -> None:
        dt = self.p['real_time_factor'] / self.p['tick_rate_hz']
        t = self.sim.time
        if self.p['mode'] == 'demo':
            target = self._demo_pose(self.platform, t + dt, self.p['demo_fraction'])
            self.sim.set_leg_targets(inverse_kinematics(self.platform, target).extensions_m[0])
        elif self.p['mode'] == 'hold':
            self.sim.set_leg_targets(
                inverse_kinematics(self.platform, self.platform.home_pose).extensions_m[0])
        self.sim.step(dt)
        now_ns = int(round((self._t0 + self.sim.time) * 1e9))
        self.clock_pub.publish(Clock(clock=ns_to_stamp(now_ns)))
        self._publish_tick(now_ns)
        if self.sim.time + 1e-9 >= self._next_frame:
            self._next_frame += self._frame_period
            self._publish_ground_truth(now_ns)

    def _publish_tick(self, now_ns: int) -> None:
        """Per-tick ground truth, only while someone listens (it costs ~1 ms a tick)."""
        stamp = ns_to_stamp(now_ns)
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, 'base_link'
        if self.tick_pub.get_subscription_count() > 0:
            pose.pose = pose_to_msg(self.sim.plate_pose())
            self.tick_pub.publish(pose)
        if self.twist_pub.get_subscription_count() == 0:
            return
        linear, angular = self.sim.plate_twist()
        twist = TwistStamped()
        twist.header = pose.header
        twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = map(float, linear)
        twist.twist.angular.x, twist.twist.angular.y, twist.twist.angular.z = map(float, angular)
        self.twist_pub.publish(twist)

    def _publish_ground_truth(self, now_ns: int) -> None:
        stamp = ns_to_stamp(now_ns)
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, 'base_link'
        pose.pose = pose_to_msg(self.sim.plate_pose())
        self.pose_pub.publish(pose)
        legs = JointState()
        legs.header.stamp, legs.header.frame_id = stamp, 'base_link'
        legs.name = list(LEG_NAMES)
        legs.position = [float(v) for v in self.sim.leg_extensions()]
        legs.velocity = [float(v) for v in self.sim.leg_velocities()]
        self.legs_pub.publish(legs)
        self.frame_rate.tick(time.monotonic())

    def _status(self, now: float) -> Status:
        """The ground-truth (frame trigger) rate against frame_rate_hz, a clipped or invalid
        command (WARN), a non-finite state (ERROR)."""
        rate = self.frame_rate.status(now)
        parts = [Status(rate.level, rate.message.replace('events', 'ground-truth frames'))]
        if not self._command_ok:
            parts.append(Status(WARN, 'command clipped/invalid'))
        if not np.all(np.isfinite(self.sim.leg_extensions())):
            parts.append(Status(ERROR, 'simulation state is not finite'))
        top = worst(parts)
        return Status(top.level, top.message, {**rate.values,
                                               'sim_time_s': f'{self.sim.time:.3f}',
                                               'mode': self.p['mode']})


def main(args=None) -> int:
    return run_node(SimNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
