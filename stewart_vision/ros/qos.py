"""The QoS profiles of the graph: sensor data for camera streams, reliable-latest for results,
transient local for camera poses."""

from __future__ import annotations

from stewart_vision.ros.params import ParameterError
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data, qos_profile_system_default)


QOS_CHOICES = ('sensor_data', 'reliable', 'system_default')


def image_qos(name: str) -> QoSProfile:
    """Image stream QoS by name: sensor_data (best effort, keep last 1 here), reliable or the
    system default."""
    if name == 'sensor_data':
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=qos_profile_sensor_data.reliability,
                          durability=qos_profile_sensor_data.durability)
    if name == 'reliable':
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE)
    if name == 'system_default':
        return qos_profile_system_default
    raise ParameterError(f'qos = {name!r} is not one of {list(QOS_CHOICES)}')


SENSOR_QOS = image_qos('sensor_data')
# Results (markers, poses, leg lengths): reliable with a small depth, so reliable and
# best-effort subscribers both connect and a slow one never builds a backlog.
RESULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                        reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
