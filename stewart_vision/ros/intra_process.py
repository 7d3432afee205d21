"""Intra-process delivery: the Python graph's equivalent of rclcpp's intra-process communication.

Nodes in one process (the ``pipeline`` executable, a benchmark) hand the core object itself to
each other, without serialising it and without DDS: the camera's numpy frame with its header
(:class:`LocalImage`), the detector's corners (:class:`LocalMarker`), the estimator's pose
with the leg solution it already computed (:class:`LocalPose`) and the IK's leg lengths
(:class:`LocalLegs`).

Design (small on purpose; the nodes call it from a few lines each):

* A process-wide registry keyed by ``(context, fully resolved topic name)``.
  :func:`subscribe` registers a node's existing DDS subscription there; :func:`publisher` wraps
  a node's DDS publisher in an :class:`IntraProcessPublisher`.
* ``IntraProcessPublisher.publish(obj)`` hands ``obj`` to every QoS-compatible subscriber of
  the same topic in the same context, then publishes ``obj.to_msg()`` to DDS only when
  ``get_subscription_count()`` shows a subscriber that is not one of those (another process,
  a tool, a node that did not register), or when no in-process subscriber exists at all. The
  message is built only then. A plain ROS message can be published too.
* Hand-over happens on the subscriber's executor: the object goes into the subscriber's queue,
  bounded by its QoS depth (KEEP_LAST; the oldest is dropped, counted in ``dropped``), and a
  guard condition of the subscriber's node wakes its executor, which runs the subscription's
  own callback. So callbacks never run on the publisher's thread, and a slow subscriber gets
  the newest values, never a backlog: the same latest-value semantics as the DDS path.
* The subscription keeps its DDS side, so a publisher in another process still reaches it.
  When a publisher of that topic is registered in-process as well, a message that comes both
  ways (DDS, because someone outside also subscribes) is delivered once: the subscriber
  remembers the stamps it delivered recently and drops the second copy.
* Topic names, stamps and headers are unchanged. The objects are read-only views; a
  publisher must not write into an array it has published.

* A *polled* subscriber (:func:`subscribe_polled`, for a consumer that wants the newest
  values at its own pace, such as the viewer) has no DDS side and no guard condition: a
  publisher only queues ``(obj, monotonic time of the hand-over)`` for it, and the node drains
  the queue with the handle's ``drain()`` on whatever thread it likes, in the order it
  chooses. Nothing wakes its executor, which
  on the graph's hot topics (markers, camera_info) is what made the in-process view cost the
  loop time. Use it only where an in-process publisher exists (:func:`has_local_publisher`);
  the caller keeps a DDS subscription otherwise.

``set_enabled(False)`` (or ``STEWART_VISION_INTRA_PROCESS=0`` in the environment) turns it
off for publishers and subscribers created afterwards: everything goes through DDS, as it did
before this module.
"""

from __future__ import annotations

import collections
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

_ENABLED = os.environ.get('STEWART_VISION_INTRA_PROCESS', '1') != '0'
_LOCK = threading.Lock()
_SUBSCRIBERS: dict[tuple[int, str], list['_LocalSubscriber']] = {}
_PUBLISHERS: dict[tuple[int, str], int] = {}
_RECENT_STAMPS = 16


def set_enabled(enabled: bool) -> None:
    """Turn intra-process delivery on or off for publishers and subscribers created later."""
    global _ENABLED
    _ENABLED = bool(enabled)


def enabled() -> bool:
    return _ENABLED


# --- what travels in-process -------------------------------------------------------------------
@dataclass(frozen=True)
class LocalImage:
    """``image_raw`` in-process: an RGB uint8 (H, W, 3) array (read-only) and its header."""

    header: Any
    image: np.ndarray

    def to_msg(self):
        from stewart_vision.ros.conversions import image_to_msg
        return image_to_msg(self.image, self.header)


@dataclass(frozen=True)
class LocalMarker:
    """``<camera>/marker`` in-process: the four corners (4, 2) in px, or None (not found)."""

    header: Any
    corners: np.ndarray | None

    def to_msg(self):
        from stewart_vision.ros.conversions import corners_to_polygon
        return corners_to_polygon(self.corners, self.header)


@dataclass(frozen=True)
class LocalPose:
    """``pose`` in-process: the plate pose (core Pose, base frame) and, when the estimator
    computed it, the pose's leg solution and the platform it is for, and the twist of the
    same frame set (core Twist; None: no twist for this stamp)."""

    header: Any
    pose: Any
    legs: Any = None
    platform: Any = None
    twist: Any = None

    def to_msg(self):
        from geometry_msgs.msg import PoseStamped
        from stewart_vision.ros.conversions import pose_to_msg
        msg = PoseStamped()
        msg.header = self.header
        msg.pose = pose_to_msg(self.pose)
        return msg


@dataclass(frozen=True)
class LocalLegs:
    """``leg_lengths`` in-process: the six lengths (a tuple, m) in ``names`` order, their
    rates (a tuple, m/s; empty without a twist) and the pose's header; ``fill`` writes them
    into a reused JointState."""

    header: Any
    name: tuple
    position: tuple
    velocity: tuple = ()

    def to_msg(self):
        from sensor_msgs.msg import JointState
        return self.fill(JointState())

    def fill(self, msg):
        msg.header = self.header
        msg.name = list(self.name)
        msg.position = list(self.position)
        msg.velocity = list(self.velocity)
        return msg


def readonly(image: np.ndarray) -> np.ndarray:
    """A read-only view of ``image`` (what a LocalImage carries)."""
    view = image.view()
    view.flags.writeable = False
    return view


# --- registry ------------------------------------------------------------------------------
def _key(node, topic_name: str) -> tuple[int, str]:
    return (id(node.context), topic_name)


def _stamp_key(obj):
    header = getattr(obj, 'header', None)
    stamp = getattr(header, 'stamp', None)
    return None if stamp is None else (stamp.sec, stamp.nanosec, header.frame_id)


def _compatible(pub_qos, sub_qos) -> bool:
    """DDS request/offer rules for reliability and durability."""
    if (sub_qos.reliability == ReliabilityPolicy.RELIABLE
            and pub_qos.reliability == ReliabilityPolicy.BEST_EFFORT):
        return False
    if (sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and pub_qos.durability == DurabilityPolicy.VOLATILE):
        return False
    return True


class _LocalSubscriber:
    """One registered subscription: a queue bounded by its QoS depth, drained on its node's
    executor (guard condition), delivering to the subscription's own callback."""

    has_dds = True
    notify = None

    def __init__(self, node, subscription):
        self.node = node
        self.subscription = subscription
        self.key = _key(node, subscription.topic_name)
        qos = subscription.qos_profile
        depth = qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 else 1
        self.qos = qos
        self.queue: collections.deque = collections.deque(maxlen=depth)
        self.recent: collections.deque = collections.deque(maxlen=_RECENT_STAMPS)
        self.delivered = self.dropped = self.duplicates = 0
        self.callback = subscription.callback
        subscription.callback = self._from_dds
        self.guard = node.create_guard_condition(self._drain,
                                                 callback_group=subscription.callback_group)

    def offer(self, obj) -> None:
        """Called on the publisher's thread: queue (dropping the oldest) and wake the executor."""
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(obj)
        try:
            self.guard.trigger()
        except Exception:  # noqa: BLE001 - the node was destroyed: forget it
            _forget(self)

    def _deliver(self, obj) -> None:
        key = _stamp_key(obj)
        if key is not None and _PUBLISHERS.get(self.key):
            if key in self.recent:
                self.duplicates += 1
                return
            self.recent.append(key)
        self.delivered += 1
        self.callback(obj)

    def _drain(self) -> None:
        while True:
            try:
                obj = self.queue.popleft()
            except IndexError:
                return
            self._deliver(obj)

    def _from_dds(self, msg) -> None:
        self._deliver(msg)


class _PolledSubscriber:
    """A polled registration (see the module doc): no DDS side, no wake; ``callback(obj,
    handed_over_monotonic_s)`` runs in :meth:`drain`."""

    has_dds = False

    def __init__(self, node, topic_name: str, qos, callback, depth: int, notify=None):
        self.node = node
        self.key = _key(node, topic_name)
        self.topic_name = topic_name
        self.qos = qos
        self.callback = callback
        self.notify = notify
        self.queue: collections.deque = collections.deque(maxlen=max(1, int(depth)))
        self.delivered = self.dropped = 0

    def offer(self, obj) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append((obj, time.monotonic()))

    def drain(self) -> int:
        n = 0
        while True:
            try:
                obj, t = self.queue.popleft()
            except IndexError:
                return n
            self.delivered += 1
            n += 1
            self.callback(obj, t)


def _register(sub) -> None:
    # Copy on write: publishers iterate the list without the lock, so it is replaced, never
    # changed in place (a removal while a publisher iterates would skip a subscriber).
    with _LOCK:
        _SUBSCRIBERS[sub.key] = [*_SUBSCRIBERS.get(sub.key, []), sub]


def _forget(sub) -> None:
    with _LOCK:
        lst = _SUBSCRIBERS.get(sub.key, [])
        if sub in lst:
            _SUBSCRIBERS[sub.key] = [s for s in lst if s is not sub]


def subscribe(node, subscription):
    """Register ``subscription`` (created by ``node``) for intra-process delivery; its callback
    then receives either the ROS message (from DDS) or the object an in-process publisher
    handed over (LocalImage, LocalMarker, LocalPose or a message). Returns the subscription."""
    if not _ENABLED:
        return subscription
    sub = _LocalSubscriber(node, subscription)
    _register(sub)
    node.__dict__.setdefault('_intra_process_subscribers', []).append(sub)
    return subscription


def unsubscribe(node, subscription) -> None:
    """Forget one subscription :func:`subscribe` registered (call before destroying it), or
    a handle :func:`subscribe_polled` returned."""
    subs = node.__dict__.get('_intra_process_subscribers', [])
    for sub in [s for s in subs if s is subscription or getattr(s, 'subscription', None)
                is subscription]:
        subs.remove(sub)
        _forget(sub)
        if sub.has_dds:
            node.destroy_guard_condition(sub.guard)


def has_local_publisher(node, topic: str) -> bool:
    """An in-process publisher of ``topic`` (resolved for ``node``) is registered."""
    return _ENABLED and bool(_PUBLISHERS.get(_key(node, node.resolve_topic_name(topic))))


def subscribe_polled(node, topic: str, qos, callback, depth: int = 8,
                     notify=None) -> _PolledSubscriber:
    """Register a polled subscriber of ``topic`` for ``node`` (see the module doc): the
    newest ``depth`` hand-overs wait for the handle's ``drain()``, which calls ``callback(obj,
    handed_over_monotonic_s)``; ``notify()``, if given, is called on the publisher's thread
    after each hand-over, once the DDS publish is done (say, a threading.Event's set: it must
    be that quick). Returns the handle for :func:`unsubscribe`."""
    sub = _PolledSubscriber(node, node.resolve_topic_name(topic), qos, callback, depth, notify)
    _register(sub)
    node.__dict__.setdefault('_intra_process_subscribers', []).append(sub)
    return sub


def unsubscribe_node(node) -> None:
    """Forget ``node``'s registrations (call before destroying it)."""
    subs = node.__dict__.pop('_intra_process_subscribers', [])
    for sub in subs:
        _forget(sub)
    with _LOCK:
        for pub in node.__dict__.pop('_intra_process_publishers', []):
            if _PUBLISHERS.get(pub.key):
                _PUBLISHERS[pub.key] -= 1


class IntraProcessPublisher:
    """A node's DDS publisher plus in-process hand-over (see the module doc)."""

    def __init__(self, node, publisher):
        self.publisher = publisher
        self.key = _key(node, publisher.topic_name)
        self.qos = publisher.qos_profile
        self.enabled = _ENABLED
        self.local = self.dds = 0      # hand-overs and DDS publishes (for benchmarks/tests)
        if self.enabled:
            with _LOCK:
                _PUBLISHERS[self.key] = _PUBLISHERS.get(self.key, 0) + 1
            node.__dict__.setdefault('_intra_process_publishers', []).append(self)

    @property
    def topic_name(self) -> str:
        return self.publisher.topic_name

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()

    def local_subscribers(self) -> list:
        if not self.enabled:
            return []
        subs = _SUBSCRIBERS.get(self.key)
        return [s for s in subs if _compatible(self.qos, s.qos)] if subs else []

    def publish(self, obj, to_msg: Callable[[Any], Any] | None = None) -> None:
        """Hand ``obj`` to the in-process subscribers and, when someone else subscribes,
        publish ``to_msg(obj)`` (default ``obj.to_msg()``, or ``obj`` when it is a message)
        to DDS."""
        subs = self.local_subscribers()
        for sub in subs:
            sub.offer(obj)
        self.local += len(subs)
        # DDS too when someone besides the in-process subscribers that have a DDS side
        # (a polled one has none) subscribes, or when nobody in-process does.
        if not subs or self.publisher.get_subscription_count() > sum(s.has_dds for s in subs):
            if to_msg is not None:
                msg = to_msg(obj)
            else:
                msg = obj.to_msg() if hasattr(obj, 'to_msg') else obj
            self.publisher.publish(msg)
            self.dds += 1
        # Polled subscribers hear of it last: DDS subscribers are not kept waiting for them.
        for sub in subs:
            if sub.notify is not None:
                sub.notify()


def publisher(node, dds_publisher) -> IntraProcessPublisher:
    """Wrap ``dds_publisher`` (created by ``node``) for intra-process hand-over."""
    return IntraProcessPublisher(node, dds_publisher)
