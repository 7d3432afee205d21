"""Shared node plumbing: parameter declaration from specs, QoS profiles, message conversion,
and the Jazzy-style entry point."""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data, qos_profile_system_default)
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose as PoseMsg
from sensor_msgs.msg import CameraInfo, Image

from stewart_vision.camera_model import CameraModel
from stewart_vision.parameter_spec import Param
from stewart_vision.pose import Pose


class ParameterError(ValueError):
    """A parameter value that is not allowed; the node refuses to start."""


def declare_parameters(node: Node, specs: tuple[Param, ...]) -> dict:
    """Declare every spec with a descriptor; return {name: value}; raise ParameterError."""
    values = {}
    for p in specs:
        desc = ParameterDescriptor(description=p.description + (f' [{p.unit}]' if p.unit else ''),
                                   read_only=p.read_only)
        if p.choices:
            desc.additional_constraints = f'one of {list(p.choices)}'
        is_num = isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
        if is_num and (p.min_value is not None or p.max_value is not None):
            lo = -1e300 if p.min_value is None else p.min_value
            hi = 1e300 if p.max_value is None else p.max_value
            if isinstance(p.default, int):
                desc.integer_range = [IntegerRange(from_value=int(max(lo, -2**62)),
                                                   to_value=int(min(hi, 2**62)), step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                                to_value=float(hi), step=0.0)]
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        try:
            value = node.declare_parameter(p.name, default, desc).value
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types for bad overrides
            raise ParameterError(f'parameter {p.name}: {exc}') from None
        problem = p.check(value)
        if problem:
            raise ParameterError(f'{problem} ({p.description})')
        values[p.name] = value
    return values


def on_dynamic_update(specs: tuple[Param, ...], apply):
    """A set-parameters callback that checks dynamic values against their specs."""
    by_name = {p.name: p for p in specs}

    def callback(params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            spec = by_name.get(prm.name)
            problem = spec.check(prm.value) if spec else None
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        apply({prm.name: prm.value for prm in params})
        return SetParametersResult(successful=True)
    return callback


# --- QoS ---------------------------------------------------------------------------------------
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


# --- conversions -------------------------------------------------------------------------------
def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def image_to_msg(image: np.ndarray, header) -> Image:
    """RGB uint8 (H, W, 3) array to sensor_msgs/Image rgb8 (bytes assignment: fast)."""
    msg = Image()
    msg.header = header
    msg.height, msg.width = int(image.shape[0]), int(image.shape[1])
    msg.encoding = 'rgb8'
    msg.step = msg.width * 3
    msg.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    return msg


ENCODINGS = {'rgb8': (3, False), 'bgr8': (3, True), 'mono8': (1, False)}


def msg_to_image(msg: Image) -> np.ndarray:
    """sensor_msgs/Image (rgb8, bgr8 or mono8) to an RGB uint8 array without copying when it
    can; raises ValueError for other encodings or inconsistent sizes."""
    if msg.encoding not in ENCODINGS:
        raise ValueError(f'image encoding {msg.encoding!r} is not supported '
                         f'(use one of {list(ENCODINGS)})')
    channels, bgr = ENCODINGS[msg.encoding]
    row = msg.width * channels
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise ValueError(f'image of {msg.width}x{msg.height} {msg.encoding} with step '
                         f'{msg.step} has {len(msg.data)} bytes: inconsistent')
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height)
    img = buf.reshape(msg.height, msg.step)[:, :row].reshape(msg.height, msg.width, channels)
    if channels == 1:
        return np.repeat(img, 3, axis=2)
    return img[..., ::-1] if bgr else img


def camera_info_msg(camera: CameraModel, header) -> CameraInfo:
    msg = CameraInfo()
    msg.header = header
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = 'plumb_bob'
    msg.d = [float(v) for v in camera.d]
    msg.k = [float(v) for v in camera.k.ravel()]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(v) for v in camera.projection_matrix().ravel()]
    return msg


def camera_from_info(msg: CameraInfo, name: str, pose: Pose | None = None) -> CameraModel:
    d = list(msg.d)[:5] if len(msg.d) else [0.0] * 5
    return CameraModel(name, int(msg.width), int(msg.height),
                       np.array(msg.k, dtype=float).reshape(3, 3), np.array(d), pose)


def pose_to_msg(pose: Pose) -> PoseMsg:
    msg = PoseMsg()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pose.position)
    q = pose.quaternion
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (
        float(v) for v in q)
    return msg


def msg_to_pose(msg: PoseMsg) -> Pose:
    o, p = msg.orientation, msg.position
    return Pose([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])


def diagnostic(node: Node, name: str, level: int, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([level]), name=f'{node.get_name()}: {name}',
                            message=message, hardware_id=node.get_namespace(),
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def diagnostic_array(node: Node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = statuses
    return msg


OK, WARN, ERROR, STALE = 0, 1, 2, 3


def print_help(summary: str, specs: tuple[Param, ...]) -> None:
    from stewart_vision.parameter_spec import markdown_table
    print(summary)
    print('\nUsage: ros2 run stewart_vision <executable> [--ros-args -p name:=value ...'
          ' --params-file FILE]\n\nParameters:')
    print(markdown_table(specs))


def wants_help(argv) -> bool:
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return '-h' in user or '--help' in user


def run_node(node_factory, summary: str, specs: tuple[Param, ...], args=None) -> int:
    """Jazzy entry point: init, build the node before try, spin, shut down cleanly.

    ``--help`` prints the summary and parameter table. A ParameterError (or ValueError) while
    building the node is one clear error line and exit code 2, not a traceback.
    """
    argv = list(args if args is not None else sys.argv)
    if wants_help(argv):
        print_help(summary, specs)
        return 0
    rclpy.init(args=argv)
    try:
        node = node_factory()
    except ValueError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
