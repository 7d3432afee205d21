"""The graph's topics as the types their callbacks receive, whichever way an item came.

Each :class:`TopicType` names the message type of a topic, the item a callback receives
(:class:`Frame`, :class:`MarkerCorners`, :class:`Estimate`, :class:`LegLengths`, or the
CameraInfo message itself) and the two conversions between them. :func:`publisher` and
:func:`subscribe` create endpoints through the context's in-process hub
(stewart_vision.ros.intra_process): in one process the item is handed over as it is; over DDS
the message is converted to the item once, at the subscription, and a message that cannot be
converted goes to the subscription's ``on_error(header, exc)`` (by default it is skipped with
a throttled warning, intra_process.skip_bad).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState

from stewart_vision.estimation.motion import Twist
from stewart_vision.geometry.kinematics import LegSolution
from stewart_vision.geometry.platform import LEG_NAMES, Platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.ros import intra_process
from stewart_vision.ros.conversions import (corners_to_polygon, decode_compressed,
                                            image_to_msg, msg_to_image, msg_to_pose,
                                            polygon_corners, pose_to_msg)

# |q| of a PoseStamped may differ from 1 by this fraction (a float64 normalised quaternion is
# within ~1e-15); a larger difference is refused, never silently normalised.
QUATERNION_TOLERANCE = 1e-6
# Twists kept (by stamp and frame) for the poses that follow them over DDS.
RECENT_TWISTS = 16


@dataclass(frozen=True)
class Frame:
    """``<camera>/image_raw``: an RGB uint8 (H, W, 3) array and the image's header. The array
    is read-only, whichever way the frame came; a published one is shared with every
    in-process subscriber."""

    header: Any
    image: np.ndarray


@dataclass(frozen=True)
class MarkerCorners:
    """``<camera>/marker``: the four corners (4, 2) in raw-image px, clockwise on screen from
    the top-left one (read-only, shared with every in-process subscriber), or None when the
    marker was not found; the source image's header."""

    header: Any
    corners: np.ndarray | None


@dataclass(frozen=True)
class Estimate:
    """``pose``: the plate pose (base frame) and, where known, its leg solution with the
    platform it is for and the twist of the same frame set (None: not known)."""

    header: Any
    pose: Pose
    legs: LegSolution | None = None
    platform: Platform | None = None
    twist: Twist | None = None


@dataclass(frozen=True)
class LegLengths:
    """``leg_lengths``: the six extensions (m) in ``name`` order, their rates (m/s; empty
    when unknown) and the pose's header."""

    header: Any
    name: tuple
    position: tuple
    velocity: tuple = ()

    def fill(self, msg: JointState) -> JointState:
        """Write these values into ``msg`` (a reused JointState) and return it."""
        msg.header = self.header
        msg.name = list(self.name)
        msg.position = list(self.position)
        msg.velocity = list(self.velocity)
        return msg


# --- conversions -----------------------------------------------------------------------------
def frame_from_msg(msg: Image) -> Frame:
    """sensor_msgs/Image (rgb8, bgr8, mono8) as a Frame; ValueError for another encoding."""
    return Frame(msg.header, intra_process.readonly(msg_to_image(msg)))


def frame_from_compressed(msg: CompressedImage) -> Frame:
    """sensor_msgs/CompressedImage (jpeg, png) as the Frame the raw path gives; ValueError
    when it does not decode."""
    return Frame(msg.header, intra_process.readonly(decode_compressed(msg.format, msg.data)))


def frame_to_msg(frame: Frame) -> Image:
    return image_to_msg(frame.image, frame.header)


def marker_from_msg(msg: PolygonStamped) -> MarkerCorners:
    """An empty or non-finite polygon is a marker not found."""
    corners = polygon_corners(msg)
    return MarkerCorners(msg.header, None if corners is None else intra_process.readonly(corners))


def marker_to_msg(marker: MarkerCorners) -> PolygonStamped:
    return corners_to_polygon(marker.corners, marker.header)


def pose_problem(msg: PoseStamped) -> str | None:
    """Why a PoseStamped's pose is no pose, or None: not finite, or a quaternion that is not
    unit to QUATERNION_TOLERANCE."""
    p, o = msg.pose.position, msg.pose.orientation
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z, o.x, o.y, o.z, o.w)):
        return 'pose is not finite'
    norm = math.sqrt(o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w)
    if not abs(norm - 1.0) <= QUATERNION_TOLERANCE:
        return f'pose quaternion is not unit (|q| = {norm:.9g})'
    return None


def estimate_from_msg(msg: PoseStamped, twist: Twist | None = None) -> Estimate:
    """A PoseStamped as an Estimate (no legs); ValueError saying what :func:`pose_problem`
    finds."""
    problem = pose_problem(msg)
    if problem:
        raise ValueError(problem)
    return Estimate(msg.header, msg_to_pose(msg.pose), twist=twist)


def estimate_to_msg(estimate: Estimate) -> PoseStamped:
    msg = PoseStamped()
    msg.header = estimate.header
    msg.pose = pose_to_msg(estimate.pose)
    return msg


def legs_from_msg(msg: JointState) -> LegLengths:
    """A JointState as LegLengths; ValueError unless it names leg_1..leg_6 in order with six
    positions and no or six velocities."""
    if list(msg.name) != list(LEG_NAMES) or len(msg.position) != 6 \
            or len(msg.velocity) not in (0, 6):
        raise ValueError(f'leg lengths need {list(LEG_NAMES)} with six positions, got '
                         f'{list(msg.name)} with {len(msg.position)}')
    return LegLengths(msg.header, tuple(msg.name), tuple(msg.position), tuple(msg.velocity))


def legs_to_msg(legs: LegLengths) -> JointState:
    return legs.fill(JointState())


def twist_from_msg(msg: TwistStamped) -> Twist:
    lin, ang = msg.twist.linear, msg.twist.angular
    return Twist(np.array([lin.x, lin.y, lin.z]), np.array([ang.x, ang.y, ang.z]))


def _same(msg):
    return msg


@dataclass(frozen=True)
class TopicType:
    """A topic's message type, the item its callbacks receive and the conversions."""

    msg_type: type
    from_msg: Callable[[Any], Any]
    to_msg: Callable[[Any], Any]


FRAME = TopicType(Image, frame_from_msg, frame_to_msg)
COMPRESSED_FRAME = TopicType(CompressedImage, frame_from_compressed, None)   # subscribe only
MARKER = TopicType(PolygonStamped, marker_from_msg, marker_to_msg)
ESTIMATE = TopicType(PoseStamped, estimate_from_msg, estimate_to_msg)
LEGS = TopicType(JointState, legs_from_msg, legs_to_msg)
CAMERA_INFO = TopicType(CameraInfo, _same, _same)


# --- endpoints -------------------------------------------------------------------------------
def publisher(node, kind: TopicType, topic: str, qos,
              to_msg: Callable[[Any], Any] | None = None) -> intra_process.Publisher:
    """A publisher of ``kind`` items on ``topic``; ``to_msg`` replaces the kind's conversion
    (say, one that fills a reused message)."""
    return intra_process.hub(node.context).publisher(node, kind.msg_type, topic, qos,
                                                     to_msg or kind.to_msg)


def subscribe(node, kind: TopicType, topic: str, qos, callback,
              on_error=None) -> intra_process.Subscription:
    """``callback(item)`` for every ``kind`` item on ``topic``, in-process or from DDS;
    ``on_error(header, exc)`` for a message that does not convert."""
    return intra_process.hub(node.context).subscription(
        node, kind.msg_type, topic, qos, callback, kind.from_msg, on_error)


def subscribe_dds(node, kind: TopicType, topic: str, qos, callback, on_error=None):
    """A DDS-only subscription (no in-process side): ``callback(kind.from_msg(msg))``, or
    ``on_error(header, exc)`` (default: intra_process.skip_bad) for a message that does not
    convert. Returns the rclpy subscription."""
    on_error = on_error or intra_process.skip_bad(node, topic)

    def convert(msg):
        try:
            item = kind.from_msg(msg)
        except ValueError as exc:
            return on_error(msg.header, exc)
        callback(item)
    return node.create_subscription(kind.msg_type, topic, convert, qos)


def subscribe_estimates(node, topic: str, twist_topic: str, qos, callback,
                        on_error=None) -> intra_process.Subscription:
    """``callback(estimate)`` for every pose on ``topic`` with the twist of exactly its
    stamp and frame: in-process the estimator's own; over DDS the newest of the last
    RECENT_TWISTS on ``twist_topic`` with that header (the estimator publishes a set's twist
    before its pose), else None, never another set's."""
    twists: collections.OrderedDict = collections.OrderedDict()

    def keep(msg: TwistStamped) -> None:
        twists[intra_process.header_key(msg.header)] = twist_from_msg(msg)
        while len(twists) > RECENT_TWISTS:
            twists.popitem(last=False)

    # Created before the pose subscription: a twist and its pose ready together are taken in
    # this order.
    node.create_subscription(TwistStamped, twist_topic, keep, qos)
    return intra_process.hub(node.context).subscription(
        node, PoseStamped, topic, qos, callback,
        lambda msg: estimate_from_msg(msg, twists.get(intra_process.header_key(msg.header))),
        on_error)
