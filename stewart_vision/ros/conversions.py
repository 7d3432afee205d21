"""Conversions between ROS messages and the core's types (stamps, images, camera_info, poses)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped, Pose as PoseMsg
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from stewart_vision.camera.model import CameraModel, camera_from_info_fields
from stewart_vision.geometry.pose import Pose
from stewart_vision.recording import image_codec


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
    can (a view of the message's buffer); raises ValueError for other encodings or inconsistent
    sizes."""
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


def decode_compressed(fmt: str, data) -> np.ndarray:
    """A sensor_msgs/CompressedImage's format and data (jpeg or png) as the RGB array the raw
    path gives (stewart_vision.recording.image_codec.decode); raises ValueError."""
    return image_codec.decode(fmt, data)


def encode_compressed(image: np.ndarray, header, fmt: str = 'jpeg',
                      quality: int = image_codec.DEFAULT_JPEG_QUALITY) -> CompressedImage:
    """An RGB uint8 array as a sensor_msgs/CompressedImage in image_transport's compressed
    format (``rgb8; jpeg compressed bgr8``); raises ValueError."""
    msg = CompressedImage()
    msg.header = header
    msg.format, msg.data = image_codec.encode(image, fmt, quality)
    return msg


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
    return camera_from_info_fields(name, msg.width, msg.height, msg.k, msg.d, pose)


def pose_to_msg(pose: Pose) -> PoseMsg:
    msg = PoseMsg()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pose.position)
    q = pose.quaternion
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (
        float(v) for v in q)
    return msg


def msg_to_pose(msg: PoseMsg) -> Pose:
    """geometry_msgs/Pose to a core Pose (normalised; ValueError for a zero quaternion)."""
    o, p = msg.orientation, msg.position
    return Pose([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])


def corners_to_polygon(corners: np.ndarray | None, header) -> PolygonStamped:
    """A marker's four corners (4, 2) in px (None: not found, an empty polygon)."""
    poly = PolygonStamped()
    poly.header = header
    if corners is not None:
        poly.polygon.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in corners]
    return poly


def polygon_corners(msg: PolygonStamped) -> np.ndarray | None:
    """The (4, 2) corners in px of a ``<camera>/marker`` PolygonStamped; None when the marker
    was not found (an empty or non-finite polygon)."""
    pts = np.array([[p.x, p.y] for p in msg.polygon.points], dtype=float)
    return pts if pts.shape == (4, 2) and np.all(np.isfinite(pts)) else None
