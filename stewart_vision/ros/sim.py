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

``lockstep`` (on in ``pipeline`` and config/pipeline.yaml, off for the standalone ``sim``):
the sim advances to the next frame trigger only once every camera of the platform description
has published the current one (its ``<camera>/camera_info`` stamped with the trigger), so the
cameras never drop a trigger however slowly they render: sim time runs slower than wall time
instead (the real-time factor is in the diagnostics). While it waits the physics holds just
before the next trigger and ``/clock`` keeps being published at the held time, so every
node's stale checks see the same still clock. A camera that has not answered a trigger within
``lockstep_timeout_s`` of wall time is reported (WARN, naming it) and not waited for until it
answers a trigger again; a camera whose stamps are no trigger's is free-running and never
waited for. So a stopped camera, free-running cameras or no cameras never stop the sim.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.ros.conversions import ns_to_stamp, pose_to_msg, stamp_to_ns
from stewart_vision.monitoring.status import (ERROR, OK, WARN, FrequencyStatus,
                                              Status, worst)
from stewart_vision.ros import topics
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param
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
    Param('real_time_factor', 1.0, 'Sim seconds per wall second (with lockstep: at most)',
          min_value=0.01, max_value=10.0),
    Param('lockstep', False, 'Advance to the next frame trigger only once every camera has '
          'published the current one (sim time then runs as fast as the cameras render); '
          'true in pipeline and config/pipeline.yaml'),
    Param('lockstep_timeout_s', 1.0, 'lockstep: a camera that has not answered a frame '
          'trigger within this wall time is reported and not waited for until it answers '
          'again', min_value=0.01, max_value=60.0, unit='s'),
    Param('demo_fraction', 0.8, 'Demo amplitude as a fraction of the motion envelope',
          min_value=0.0, max_value=1.0),
    Param('start_time_s', 1.0, 'Sim time at start (> 0 so stamps are never zero)',
          min_value=0.0, unit='s'),
)
# What the pipeline (and config/pipeline.yaml) runs the sim with, unlike the standalone sim.
PIPELINE_DEFAULTS = {'lockstep': True}
# Recent frame triggers remembered (a camera answering one of them is a triggered camera).
RECENT_TRIGGERS = 64
# Real-time factor window (wall s).
RTF_WINDOW_S = 2.0


def pipeline_specs() -> tuple:
    """SPECS with the pipeline's defaults (PIPELINE_DEFAULTS)."""
    return tuple(p.__class__(**{**p.__dict__, 'default': PIPELINE_DEFAULTS[p.name]})
                 if p.name in PIPELINE_DEFAULTS else p for p in SPECS)


SUMMARY = 'sim: MuJoCo simulation of the Stewart platform (publishes /clock and ground truth).'


class SimNode(BaseNode):
    def __init__(self, specs: tuple = SPECS, **kwargs):
        """``specs``: SPECS, or :func:`pipeline_specs` for the pipeline's defaults."""
        super().__init__('sim', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        from stewart_vision.sim.simulation import PlatformSimulation, demo_pose
        self._demo_pose = demo_pose
        self.p = declare_parameters(self, specs)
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
        self.lockstep = Lockstep(self.platform.cameras.names, self.p['lockstep_timeout_s']) \
            if self.p['lockstep'] else None
        if self.lockstep is not None:
            for cam in self.lockstep.cameras:
                # In-process (the cameras hand camera_info over) and DDS.
                topics.subscribe(self, topics.CAMERA_INFO, f'{cam}/camera_info', SENSOR_QOS,
                                 lambda m, c=cam: self._on_answer(c, m))
        self._rtf = deque()                 # (wall s, sim s) at each report
        self._held = False                  # lockstep: the last tick waited for the cameras
        self.timer = self.create_timer(1.0 / self.p['tick_rate_hz'], self._tick)
        if self.lockstep is None:
            # Ground-truth frames per wall second: frame_rate_hz x real_time_factor, at most
            # one per physics tick.
            self.frame_rate = FrequencyStatus(min(
                self.p['frame_rate_hz'] * self.p['real_time_factor'], self.p['tick_rate_hz']))
        else:
            # Lockstep: the wall rate is the cameras'; only a sim stalled past the timeout is
            # an error.
            self.frame_rate = FrequencyStatus(None, timeout_s=self.p['lockstep_timeout_s'] + 0.5)
        self.diagnostics = Updater(self)
        self.diagnostics.add('simulation', self._status)
        self.get_logger().info(f'sim in {self.p["mode"]} mode, frames at '
                               f'{self.p["frame_rate_hz"]:g} Hz of sim time'
                               + (', lockstep with ' + ', '.join(self.lockstep.cameras)
                                  if self.lockstep is not None else ''))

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

    def _on_answer(self, camera: str, msg: CameraInfo) -> None:
        self.lockstep.answer(camera, stamp_to_ns(msg.header.stamp), time.monotonic())
        if self._held and not self.lockstep.pending:
            self._tick()            # the last answer: the next trigger now, not a tick later

    def _tick(self) -> None:
        dt = self.p['real_time_factor'] / self.p['tick_rate_hz']
        t = self.sim.time
        if (self.lockstep is not None and t + dt + 1e-9 >= self._next_frame
                and self.lockstep.hold(time.monotonic())):
            # The cameras have not all published the current trigger: hold the physics just
            # before the next one, the clock still.
            self._held = True
            now_ns = int(round((self._t0 + t) * 1e9))
            self.clock_pub.publish(Clock(clock=ns_to_stamp(now_ns)))
            return
        self._held = False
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
        if self.lockstep is not None:
            self.lockstep.trigger(now_ns, time.monotonic())
        self.pose_pub.publish(pose)
        legs = JointState()
        legs.header.stamp, legs.header.frame_id = stamp, 'base_link'
        legs.name = list(LEG_NAMES)
        legs.position = [float(v) for v in self.sim.leg_extensions()]
        legs.velocity = [float(v) for v in self.sim.leg_velocities()]
        self.legs_pub.publish(legs)
        self.frame_rate.tick(time.monotonic())

    def _status(self, now: float) -> Status:
        """The ground-truth (frame trigger) rate against frame_rate_hz (with lockstep: only
        a stall), a clipped or invalid command (WARN), a non-finite state (ERROR), with
        lockstep the cameras not answering (WARN); the real-time factor."""
        rate = self.frame_rate.status(now)
        parts = [Status(rate.level, rate.message.replace('events', 'ground-truth frames'))]
        if not self._command_ok:
            parts.append(Status(WARN, 'command clipped/invalid'))
        if not np.all(np.isfinite(self.sim.leg_extensions())):
            parts.append(Status(ERROR, 'simulation state is not finite'))
        values = {'sim_time_s': f'{self.sim.time:.3f}', 'mode': self.p['mode'],
                  'real_time_factor': f'{self._real_time_factor(now):.3f}',
                  'lockstep': 'on' if self.lockstep is not None else 'off'}
        if self.lockstep is not None:
            parts.append(self.lockstep.status(now))
        top = worst(parts)
        return Status(top.level, top.message, {**rate.values, **top.values, **values})

    def _real_time_factor(self, now: float) -> float:
        """Sim seconds per wall second over the last RTF_WINDOW_S (nan until two reports)."""
        self._rtf.append((now, self.sim.time))
        while len(self._rtf) > 2 and self._rtf[1][0] <= now - RTF_WINDOW_S:
            self._rtf.popleft()
        (w0, s0), (w1, s1) = self._rtf[0], self._rtf[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else float('nan')


class Lockstep:
    """Which cameras the sim waits for at its frame triggers (no rclpy; wall times in s).

    ``trigger(stamp)`` starts a trigger; ``answer(camera, stamp)`` is each camera_info;
    ``hold(now)`` says whether the sim must still wait before the next trigger. A camera is
    waited for unless it has not answered within ``timeout_s`` of a trigger (``lost``, until it
    answers a trigger again) or it publishes stamps that are no trigger's (``free_running``).
    """

    def __init__(self, cameras, timeout_s: float):
        self.cameras = tuple(cameras)
        self.timeout_s = float(timeout_s)
        self.lost: set = set()
        self.free_running: set = set()
        self.pending: set = set()
        self.stamp: int | None = None
        self.trigger_wall = 0.0
        self.recent: deque = deque(maxlen=RECENT_TRIGGERS)
        self.triggers = self.waits = 0
        self.held_s = 0.0               # wall time spent waiting, in all
        self._hold_since: float | None = None

    def trigger(self, stamp_ns: int, now: float) -> None:
        self._end_hold(now)
        self.stamp, self.trigger_wall = stamp_ns, now
        self.recent.append(stamp_ns)
        self.pending = {c for c in self.cameras
                        if c not in self.lost and c not in self.free_running}
        self.triggers += 1

    def answer(self, camera: str, stamp_ns: int, now: float) -> None:
        if stamp_ns not in self.recent:
            self.free_running.add(camera)       # not a trigger's stamp: its own clock
            self.lost.discard(camera)
            self.pending.discard(camera)
            return
        self.free_running.discard(camera)
        self.lost.discard(camera)               # it answers again: waited for from now on
        if stamp_ns == self.stamp:
            self.pending.discard(camera)

    def hold(self, now: float) -> bool:
        """Whether the sim must wait before the next trigger; the cameras that are past the
        timeout become ``lost`` (not waited for)."""
        if not self.pending:
            self._end_hold(now)
            return False
        if now - self.trigger_wall > self.timeout_s:
            self.lost |= self.pending
            self.pending = set()
            self._end_hold(now)
            return False
        if self._hold_since is None:
            self._hold_since = now
            self.waits += 1
        return True

    def _end_hold(self, now: float) -> None:
        if self._hold_since is not None:
            self.held_s += now - self._hold_since
            self._hold_since = None

    def status(self, now: float) -> Status:
        values = {'lockstep_waiting_for': ' '.join(sorted(self.pending)) or '-',
                  'lockstep_not_answering': ' '.join(sorted(self.lost)) or '-',
                  'lockstep_free_running': ' '.join(sorted(self.free_running)) or '-',
                  'lockstep_triggers': self.triggers, 'lockstep_waits': self.waits,
                  'lockstep_held_s': f'{self.held_s:.2f}',
                  'lockstep_timeout_s': f'{self.timeout_s:g}'}
        if self.lost:
            names = ', '.join(sorted(self.lost))
            return Status(WARN, f'lockstep: {names} did not answer a frame trigger within '
                                f'{self.timeout_s:g} s: not waited for', values)
        if self.free_running:
            return Status(OK, f'lockstep: {", ".join(sorted(self.free_running))} '
                              'free-running: not waited for', values)
        return Status(OK, 'lockstep', values)


def main(args=None) -> int:
    return run_node(SimNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
