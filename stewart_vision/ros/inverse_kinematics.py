"""Inverse-kinematics node: six leg lengths from the plate pose.

Subscribes ``pose`` (geometry_msgs/PoseStamped) and ``twist`` (geometry_msgs/TwistStamped);
publishes ``leg_lengths`` (sensor_msgs/JointState: leg_1..leg_6, position = extensions Lb1..Lb6
of eqs. 17-22 in m, velocity = their rates in m/s, the images' stamp) and ``leg_lengths/array``
(std_msgs/Float64MultiArray, the six positions). The velocity is the pose's twist through the
leg Jacobian (dL_i/dt = u_i . (v + w x r_i)), from the twist of exactly the pose's stamp and
frame (in-process the pose carries it; over DDS the estimator publishes it just before the
pose); it is empty when there is no such twist (the first sets of a motion window, a twist
that came after its pose), never another stamp's.
Reliable QoS with a small depth. A pose is refused (nothing published, ERROR on
``/diagnostics`` for a second) when its stamp is zero, its frame_id is not ``base_frame``, its
quaternion is not unit (relative error of |q| above 1e-6, or zero) or it is not finite; a pose
whose legs leave their stroke is not published either (WARN). The status is ERROR "no events"
when no leg lengths were published for 0.5 s, whatever the reason.
"""

from __future__ import annotations

import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.geometry.kinematics import inverse_kinematics, leg_velocities
from stewart_vision.monitoring.status import (ERROR, WARN, FrequencyStatus, Status,
                                              worst)
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.geometry.platform import LEG_NAMES, load_platform

SPECS = (
    PLATFORM_FILE,
    Param('base_frame', 'base_link', 'frame_id a pose must have (the platform\'s base frame)'),
)
# A refused pose is reported for this long.
HOLD_S = 1.0


def header_problem(header, base_frame: str) -> str | None:
    """Why a pose with this header cannot be turned into leg lengths, or None: a zero stamp
    (no image time) or another frame than the base frame."""
    if stamp_to_ns(header.stamp) == 0:
        return 'pose stamp is zero (not the stamp of any image)'
    if header.frame_id != base_frame:
        return f'pose frame_id {header.frame_id!r} is not the base frame {base_frame!r}'
    return None


SUMMARY = 'inverse_kinematics: leg extensions (m) from the plate pose, for a leg controller.'


class InverseKinematicsNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('inverse_kinematics', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self._out = JointState(name=list(LEG_NAMES), position=[0.0] * 6)
        # In-process too (the viewer polls it); DDS gets the reused message, refilled.
        self.legs_pub = topics.publisher(self, topics.LEGS, 'leg_lengths', RESULT_QOS,
                                         to_msg=lambda legs: legs.fill(self._out))
        self.array_pub = self.create_publisher(Float64MultiArray, 'leg_lengths/array',
                                               RESULT_QOS)
        topics.subscribe_estimates(self, 'pose', 'twist', RESULT_QOS,
                                   lambda e: self._on_pose(e), self._on_bad_pose)
        self._arr = Float64MultiArray()
        self._arr.layout.dim = [MultiArrayDimension(label='leg', size=6, stride=6)]
        self.published = self.out_of_stroke = self.invalid = 0
        self.with_velocity = 0
        self.last_problem = 'no pose yet'
        self.rate = FrequencyStatus(None)
        self.problem: tuple[float, int, str] | None = None    # (monotonic s, level, why)
        self.diagnostics = Updater(self)
        self.diagnostics.add('legs', self._status)

    def _refuse(self, level: int, why: str) -> None:
        if level == ERROR:
            self.invalid += 1
        self.last_problem = why
        self.problem = (time.monotonic(), level, why)

    def _on_bad_pose(self, header, exc: Exception) -> None:
        problem = header_problem(header, self.p['base_frame']) or str(exc)
        self.get_logger().warning(f'refused: {problem}', throttle_duration_sec=5.0)
        self._refuse(ERROR, f'refused pose: {problem}')

    def _on_pose(self, estimate: topics.Estimate) -> None:
        problem = header_problem(estimate.header, self.p['base_frame'])
        if problem:
            self.get_logger().warning(f'refused: {problem}', throttle_duration_sec=5.0)
            return self._refuse(ERROR, f'refused pose: {problem}')
        pose = estimate.pose
        ik = estimate.legs            # the estimator's IK of this pose, when it is ours
        if ik is None or not _same_platform(estimate.platform, self.platform):
            ik = inverse_kinematics(self.platform, pose)
        ext = ik.extensions_m[0]
        if not np.all(np.isfinite(ext)):
            return self._refuse(ERROR, 'non-finite leg lengths')
        if not ik.reachable[0]:
            self.out_of_stroke += 1
            legs = [LEG_NAMES[i] for i in np.flatnonzero(~ik.within_stroke[0])]
            return self._refuse(WARN, f'{legs} outside stroke {list(self.platform.stroke_m)} m:'
                                      f' {np.round(ext, 5).tolist()}')
        self.last_problem = ''
        arr = self._arr    # reused: publish() serialises at once
        position = ext.tolist()
        arr.data = position
        velocity = ()
        twist = estimate.twist
        if twist is not None and np.all(np.isfinite(twist.linear)) and np.all(
                np.isfinite(twist.angular)):
            velocity = tuple(leg_velocities(self.platform, pose, twist.linear,
                                            twist.angular).tolist())
            self.with_velocity += 1
        # In-process subscribers get an immutable item; DDS the reused message.
        self.legs_pub.publish(topics.LegLengths(estimate.header, LEG_NAMES, tuple(position),
                                                velocity))
        if self.array_pub.get_subscription_count() > 0:   # volatile: else it reaches nobody
            self.array_pub.publish(arr)
        self.published += 1
        self.rate.tick(time.monotonic())

    def _status(self, now: float) -> Status:
        """ERROR when nothing was published for 0.5 s or a pose was refused in the last
        second; WARN for a recent out-of-stroke pose; else OK with the publishing rate."""
        rate = self.rate.status(now)
        parts = [Status(rate.level, rate.message.replace('events', 'leg lengths published'))]
        if self.problem and now - self.problem[0] <= HOLD_S:
            parts.append(Status(self.problem[1], self.problem[2]))
        top = worst(parts)
        return Status(top.level, top.message, {
            **rate.values, 'published': self.published, 'with_velocity': self.with_velocity,
            'out_of_stroke': self.out_of_stroke,
            'refused': self.invalid, 'last_problem': self.last_problem})


def _same_platform(a, b) -> bool:
    return a is b or (a is not None and bool(a.source) and a.source == b.source)


def main(args=None) -> int:
    return run_node(InverseKinematicsNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
