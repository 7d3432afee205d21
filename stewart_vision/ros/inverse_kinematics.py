"""Inverse-kinematics node: six leg lengths from the plate pose.

Subscribes ``pose`` (geometry_msgs/PoseStamped); publishes ``leg_lengths``
(sensor_msgs/JointState: leg_1..leg_6, position = extensions Lb1..Lb6 of eqs. 17-22 in m,
the images' stamp) and ``leg_lengths/array`` (std_msgs/Float64MultiArray, the same six numbers).
Reliable QoS with a small depth. A pose whose legs leave their stroke is not published; it is
flagged on ``/diagnostics``.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.ros.conversions import msg_to_pose
from stewart_vision.ros.diagnostics import ERROR, OK, WARN, diagnostic, diagnostic_array
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import intra_process
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.shared_params import PLATFORM_FILE
from stewart_vision.geometry.platform import LEG_NAMES, load_platform

SPECS = (
    PLATFORM_FILE,
)
SUMMARY = 'inverse_kinematics: leg extensions (m) from the plate pose, for a leg controller.'


class InverseKinematicsNode(Node):
    def __init__(self, **kwargs):
        super().__init__('inverse_kinematics', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.legs_pub = self.create_publisher(JointState, 'leg_lengths', RESULT_QOS)
        self.array_pub = self.create_publisher(Float64MultiArray, 'leg_lengths/array',
                                               RESULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        intra_process.subscribe(self, self.create_subscription(
            PoseStamped, 'pose', lambda m: self._on_pose(m), RESULT_QOS))
        self._out = JointState(name=list(LEG_NAMES), position=[0.0] * 6)
        self._arr = Float64MultiArray()
        self._arr.layout.dim = [MultiArrayDimension(label='leg', size=6, stride=6)]
        self.published = self.out_of_stroke = self.invalid = 0
        self.last_problem = 'no pose yet'
        self.create_timer(1.0, self._publish_diagnostics)

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            pose = msg_to_pose(msg.pose)
        except ValueError as exc:
            self.invalid += 1
            self.last_problem = f'invalid pose: {exc}'
            return
        ik = getattr(msg, 'legs', None)    # in-process: the estimator's IK of this pose
        if ik is None or not _same_platform(getattr(msg, 'platform', None), self.platform):
            ik = inverse_kinematics(self.platform, pose)
        ext = ik.extensions_m[0]
        if not np.all(np.isfinite(ext)):
            self.invalid += 1
            self.last_problem = 'non-finite leg lengths'
            return
        if not ik.reachable[0]:
            self.out_of_stroke += 1
            legs = [LEG_NAMES[i] for i in np.flatnonzero(~ik.within_stroke[0])]
            self.last_problem = (f'{legs} outside stroke {list(self.platform.stroke_m)} m: '
                                 f'{np.round(ext, 5).tolist()}')
            return
        self.last_problem = ''
        out, arr = self._out, self._arr    # reused: publish() serialises at once
        out.header = msg.header
        out.position = arr.data = ext.tolist()
        self.legs_pub.publish(out)
        self.array_pub.publish(arr)
        self.published += 1

    def _publish_diagnostics(self) -> None:
        level = OK if not self.last_problem else (ERROR if self.invalid else WARN)
        self.diag_pub.publish(diagnostic_array(self, [diagnostic(
            self, 'legs', level, self.last_problem or 'publishing',
            {'published': self.published, 'out_of_stroke': self.out_of_stroke,
             'invalid': self.invalid})]))


def _same_platform(a, b) -> bool:
    return a is b or (a is not None and bool(a.source) and a.source == b.source)


def main(args=None) -> int:
    return run_node(InverseKinematicsNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
