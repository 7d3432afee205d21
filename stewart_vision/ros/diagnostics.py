"""Diagnostics of every node on ``/diagnostics`` (the small equivalent of diagnostic_updater,
which is not installable here).

A node makes one :class:`Updater`, adds named tasks (functions of the monotonic time that
return a :class:`~stewart_vision.monitoring.status.Status`, e.g. a FrequencyStatus of
each stream it publishes), and the updater publishes them all as one DiagnosticArray every
``period_s`` of *wall* time, named ``<node>: <task>``, hardware_id = the node's namespace. The
timer runs on the steady clock, so diagnostics keep coming when sim time stops. A
:class:`~stewart_vision.ros.base_node.BaseNode` also gets the task ``qos``: a WARN naming any
endpoint in the graph whose QoS or type cannot match one of the node's.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from stewart_vision.monitoring.status import ERROR, OK, STALE, WARN, Status

__all__ = ['ERROR', 'OK', 'STALE', 'WARN', 'Updater', 'diagnostic', 'diagnostic_array']
# How often every node reports: with a stream timeout of at most 0.5 s a stopped stream is an
# ERROR on /diagnostics within 0.75 s.
PERIOD_S = 0.25


def diagnostic(node: Node, name: str, level: int, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([level]), name=f'{node.get_name()}: {name}',
                            message=message, hardware_id=node.get_namespace(),
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def diagnostic_array(node: Node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = statuses
    return msg


class Updater:
    """Publishes the node's tasks on /diagnostics every ``period_s`` of wall time."""

    def __init__(self, node: Node, period_s: float = PERIOD_S):
        self.node = node
        self.tasks: list[tuple[str, callable]] = []
        self.pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.timer = node.create_timer(period_s, self.update,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        if hasattr(node, 'qos_status'):     # a BaseNode: its endpoints' QoS against the graph
            self.add('qos', node.qos_status)

    def add(self, name: str, task) -> None:
        """``task(now_monotonic_s) -> Status``."""
        self.tasks.append((name, task))

    def statuses(self, now_s: float | None = None) -> list[tuple[str, Status]]:
        now_s = time.monotonic() if now_s is None else now_s
        out = []
        for name, task in self.tasks:
            try:
                status = task(now_s)
            except Exception as exc:  # noqa: BLE001 - a diagnostic must never stop the node
                status = Status(ERROR, f'diagnostic task failed: {exc!r}')
            out.append((name, status))
        return out

    def update(self) -> None:
        msgs = [diagnostic(self.node, name, s.level, s.message, s.values)
                for name, s in self.statuses()]
        if msgs:
            self.pub.publish(diagnostic_array(self.node, msgs))
