"""Closed-loop example: a leg controller that holds a target pose using vision feedback only.

Subscribes ``leg_lengths`` (sensor_msgs/JointState from the inverse_kinematics node) and
publishes ``leg_commands`` (std_msgs/Float64MultiArray, six extensions in m) — what the sim in
``command`` mode (or a real platform's driver) follows. Without fresh feedback for
``feedback_timeout_s`` it holds its last command and says so on ``/diagnostics``.
"""

from __future__ import annotations

import time

import numpy as np
from std_msgs.msg import Float64MultiArray

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.control.leg_controller import LegControllerConfig, VisionLegController
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.monitoring.status import WARN, FrequencyStatus, Status, worst
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param
from stewart_vision.geometry.platform import load_platform
from stewart_vision.geometry.pose import Pose

SPECS = (
    PLATFORM_FILE,
    Param('target_xyz_m', (0.0, 0.0, 0.0), 'Target plate position relative to home', unit='m'),
    Param('target_rpy_rad', (0.0, 0.0, 0.0), 'Target roll, pitch, yaw', unit='rad'),
    Param.of(LegControllerConfig, 'gain_per_s'),
    Param.of(LegControllerConfig, 'max_correction_m'),
    Param('feedback_timeout_s', 1.0, 'Hold the command when feedback is older than this',
          min_value=0.01, unit='s'),
    Param('command_rate_hz', 20.0, 'Command publish rate', min_value=0.5, max_value=1000.0,
          unit='Hz'),
)
SUMMARY = 'leg_controller: holds a target pose with the vision leg lengths as feedback.'


class LegControllerNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('leg_controller', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        platform = load_platform(self.p['platform_file'] or None)
        xyz, rpy = self.p['target_xyz_m'], self.p['target_rpy_rad']
        if len(xyz) != 3 or len(rpy) != 3:
            raise ValueError('target_xyz_m and target_rpy_rad need three numbers each')
        target = Pose.from_rpy(*(platform.home_pose.position + np.asarray(xyz)), *rpy)
        self.controller = VisionLegController(platform, target, LegControllerConfig(
            gain_per_s=self.p['gain_per_s'], max_correction_m=self.p['max_correction_m']))
        self.last_stamp = None
        self.last_feedback_ns = None
        self.cmd_pub = self.create_publisher(Float64MultiArray, 'leg_commands', RESULT_QOS)
        topics.subscribe(self, topics.LEGS, 'leg_lengths', RESULT_QOS, self._on_legs)
        self.create_timer(1.0 / self.p['command_rate_hz'], self._publish_command)
        self.feedback_rate = FrequencyStatus(None, timeout_s=self.p['feedback_timeout_s'])
        self.command_rate = FrequencyStatus(self.p['command_rate_hz'])
        self.diagnostics = Updater(self)
        self.diagnostics.add('control', self._status)

    def _on_legs(self, legs: topics.LegLengths) -> None:
        stamp = stamp_to_ns(legs.header.stamp)
        dt = 0.0 if self.last_stamp is None else (stamp - self.last_stamp) * 1e-9
        if dt < 0:
            return
        self.last_stamp = stamp
        self.last_feedback_ns = self.get_clock().now().nanoseconds
        self.feedback_rate.tick(time.monotonic())
        self.controller.update(np.array(legs.position), dt)

    def _feedback_fresh(self) -> bool:
        return (self.last_feedback_ns is not None and self.get_clock().now().nanoseconds -
                self.last_feedback_ns <= self.p['feedback_timeout_s'] * 1e9)

    def _publish_command(self) -> None:
        self.cmd_pub.publish(Float64MultiArray(data=[float(v) for v in
                                                     self.controller.command()]))
        self.command_rate.tick(time.monotonic())

    def _status(self, now: float) -> Status:
        """Commands published against command_rate_hz; WARN while it holds its command for
        want of fresh vision feedback."""
        cmd = self.command_rate.status(now)
        parts = [Status(cmd.level, cmd.message.replace('events', 'commands published'))]
        if not self._feedback_fresh():
            parts.append(Status(WARN, 'no fresh vision feedback: holding command'))
        top = worst(parts)
        if top.level == 0:
            top = Status(0, f'closed loop, {cmd.message}')
        return Status(top.level, top.message, {
            **cmd.values, 'feedback_hz': f'{self.feedback_rate.rate_hz(now):.2f}',
            'correction_mm': np.round(self.controller.correction_m * 1e3, 4).tolist()})


def main(args=None) -> int:
    return run_node(LegControllerNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
