"""In-process hand-over: the Python graph's counterpart of rclcpp's intra-process communication.

One :class:`Hub` per rclpy context (:func:`hub`) is the registry of the process's in-process
publishers and subscriptions, keyed by fully resolved topic name. Endpoints are created through
it, never patched afterwards:

* :meth:`Hub.publisher` creates a node's DDS publisher and returns a :class:`Publisher`. Its
  ``publish(item)`` hands ``item`` (the callbacks' type, see stewart_vision.ros.topics) to every
  in-process subscription of the topic whose QoS is compatible with the publisher's (rclpy's
  ``qos_check_compatible``: anything but ERROR), then publishes ``to_msg(item)`` to DDS only
  when the topic has a subscriber that is not one of those (another process, a tool), or
  always where the publisher is TRANSIENT_LOCAL (for late subscribers); the message is built
  only then.
* :meth:`Hub.subscription` creates a node's DDS subscription and returns a
  :class:`Subscription`. Its callback receives the same type whichever way an item came: an
  in-process hand-over as it was published, a DDS message through ``from_msg`` (a conversion
  that raises ValueError is counted in ``bad`` and goes to ``on_error(header, exc)`` instead,
  by default a warning at most every 5 s: it is skipped). In-process items are
  queued (bounded by the subscription's KEEP_LAST depth, the oldest dropped and counted) and
  delivered on the subscriber's executor, never on the publisher's thread: woken through a
  guard condition of the node, or, once :meth:`Hub.wake_with` gave the node a task
  submitter (an executor without guard conditions, rclpy's EventsExecutor), through a task
  on that executor. Every in-process item is delivered. While the topic has an in-process
  publisher, a DDS message whose header (stamp and frame_id) is that of an in-process item
  delivered recently, or waiting in the queue, is dropped, so a message that came both ways
  is delivered once, as the in-process item.
* :meth:`Hub.polled` registers a :class:`PolledSubscription`: no DDS side and no wake; a
  publisher only queues ``(item, monotonic time of the hand-over)``, and ``drain()`` delivers
  them on the calling thread; ``notify()``, if given, runs on the publisher's thread after its
  DDS publish. Use it only where :meth:`Hub.has_publisher` says a publisher exists.
* :meth:`Hub.forget_node` drops a node's endpoints from the registry (BaseNode.destroy_node
  calls it).
* :meth:`Hub.wake` gives a node a :class:`Wake`: ``trigger()`` from any thread runs a callback
  on the node's executor (a capture thread's new frame), as the subscriptions are woken.
* :meth:`Hub.wake_with` makes a node's subscriptions and wakes wake its executor with a task
  instead of a guard condition (their guard conditions are destroyed: an executor without
  guard conditions refuses a node that has any).

Items are shared, not copied: a publisher must not change an array it has published
(:func:`readonly` makes the view that travels). ``set_enabled(False)``, or
``STEWART_VISION_INTRA_PROCESS=0`` in the environment, makes endpoints created afterwards
plain DDS ones.
"""

from __future__ import annotations

import collections
import os
import threading
import time
import weakref
from typing import Any, Callable

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSCompatibility, qos_check_compatible

_ENABLED = os.environ.get('STEWART_VISION_INTRA_PROCESS', '1') != '0'
_RECENT_STAMPS = 16


def set_enabled(enabled: bool) -> None:
    """Turn in-process hand-over on or off for endpoints created later."""
    global _ENABLED
    _ENABLED = bool(enabled)


def skip_bad(node, topic: str) -> Callable[[Any, Exception], None]:
    """The default ``on_error(header, exc)``: a warning naming ``topic``, at most every 5 s."""
    logger = node.get_logger()

    def on_error(header, exc: Exception) -> None:
        logger.warning(f'{topic}: skipped a message that does not convert: {exc}',
                       throttle_duration_sec=5.0)
    return on_error


def readonly(image: np.ndarray) -> np.ndarray:
    """A read-only view of ``image`` (what a published frame carries)."""
    view = image.view()
    view.flags.writeable = False
    return view


def compatible(pub_qos, sub_qos) -> bool:
    """Whether an endpoint offering ``pub_qos`` reaches one requesting ``sub_qos`` (rclpy's
    check; a WARNING, such as a system-default policy, counts as compatible)."""
    return qos_check_compatible(pub_qos, sub_qos)[0] != QoSCompatibility.ERROR


def header_key(header):
    """A header's identity: (stamp sec, stamp nanosec, frame_id); None for no header."""
    return None if header is None else (header.stamp.sec, header.stamp.nanosec, header.frame_id)


def _depth(qos) -> int:
    return qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 else 1


class Publisher:
    """A DDS publisher plus in-process hand-over (see the module doc); ``local`` and ``dds``
    count hand-overs and DDS publishes."""

    def __init__(self, hub: 'Hub', node, msg_type, topic: str, qos,
                 to_msg: Callable[[Any], Any]):
        self.hub = hub
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self.topic_name = self.publisher.topic_name
        self.qos = self.publisher.qos_profile
        self.to_msg = to_msg
        self.enabled = _ENABLED
        self.local = self.dds = 0
        self._latched = self.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self._seen: list | None = None
        self._matched: list = []
        self._matched_dds = 0           # of _matched, those with a DDS side of their own

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()

    def local_subscribers(self) -> list:
        """The in-process subscriptions this publisher hands over to (QoS compatible)."""
        if not self.enabled:
            return []
        subs = self.hub._subscribers.get(self.topic_name, ())
        if subs is not self._seen:      # the lists are replaced, never changed in place
            self._matched = [s for s in subs if compatible(self.qos, s.qos)]
            self._matched_dds = sum(s.has_dds for s in self._matched)
            self._seen = subs
        return self._matched

    def publish(self, item, msg=None) -> None:
        """Hand ``item`` to the in-process subscriptions and, when someone else subscribes
        (or the publisher is TRANSIENT_LOCAL), publish ``msg`` (when given: the same item as a
        message already) or ``to_msg(item)`` to DDS."""
        subs = self.local_subscribers()
        for sub in subs:
            sub.offer(item)
        self.local += len(subs)
        if self._latched or self.publisher.get_subscription_count() > (
                self._matched_dds if subs else 0):
            self.publisher.publish(self.to_msg(item) if msg is None else msg)
            self.dds += 1
        for sub in subs:         # polled subscribers hear of it after the DDS publish
            if sub.notify is not None:
                sub.notify()

    def publish_message(self, msg) -> None:
        """Publish ``msg`` to DDS only, handing nothing over (in-process subscriptions get it
        through their DDS side)."""
        self.publisher.publish(msg)
        self.dds += 1


class Wake:
    """``trigger()``, from any thread, runs ``callback`` on the node's executor: through a guard
    condition of the node, or, once the hub has a task submitter for the node
    (:meth:`Hub.wake_with`), as a task."""

    def __init__(self, hub: 'Hub', node, callback, callback_group=None):
        self.hub = hub
        self.callback = callback
        self.guard = None
        self._submit = hub._submitters.get(node)
        if self._submit is None:
            self.guard = node.create_guard_condition(callback, callback_group=callback_group)

    def trigger(self) -> None:
        submit = self._submit
        if submit is None:
            try:
                self.guard.trigger()
                return
            except Exception:  # noqa: BLE001 - use() took the guard away meanwhile
                submit = self._submit
                if submit is None:
                    raise
        submit(self.callback)

    def use(self, node, submit) -> None:
        """Trigger with ``submit(callback)`` from now on; the guard condition is destroyed
        (after the switch, so a trigger from another thread meanwhile is submitted)."""
        self._submit = submit
        guard, self.guard = self.guard, None
        if guard is not None:
            node.destroy_guard_condition(guard)

    def close(self, node) -> None:
        if self.guard is not None:
            node.destroy_guard_condition(self.guard)
            self.guard = None


class Subscription:
    """A DDS subscription whose callback also receives in-process hand-overs (see the module
    doc); ``delivered``, ``dropped`` (queue overflow), ``duplicates`` (DDS copies of
    in-process items) and ``bad`` (messages that do not convert) count items."""

    has_dds = True
    notify = None

    def __init__(self, hub: 'Hub', node, msg_type, topic: str, qos, callback, from_msg,
                 on_error=None, callback_group=None):
        self.hub = hub
        self.callback = callback
        self.from_msg = from_msg
        self.on_error = on_error or skip_bad(node, topic)
        self.dds_subscription = node.create_subscription(msg_type, topic, self._from_dds, qos,
                                                         callback_group=callback_group)
        self.topic_name = self.dds_subscription.topic_name
        self.qos = self.dds_subscription.qos_profile
        self.queue: collections.deque = collections.deque(maxlen=_depth(self.qos))
        self.recent: collections.deque = collections.deque(maxlen=_RECENT_STAMPS)
        self.delivered = self.dropped = self.duplicates = self.bad = 0
        self.wake = None
        if _ENABLED:
            self.wake = Wake(hub, node, self._drain, self.dds_subscription.callback_group)
            hub._register(node, self)

    @property
    def guard(self):
        """The guard condition that wakes the executor (None: woken by tasks)."""
        return None if self.wake is None else self.wake.guard

    def offer(self, item) -> None:
        """On the publisher's thread: queue (dropping the oldest) and wake the executor."""
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(item)
        self._wake()

    def _wake(self) -> None:
        try:
            self.wake.trigger()
        except Exception:  # noqa: BLE001 - the node was destroyed: forget it
            self.hub._forget(self)

    def _use_submitter(self, node, submit) -> None:
        """Wake with ``submit(self._drain)`` from now on (the guard condition goes), and at
        once when items wait."""
        self.wake.use(node, submit)
        if self.queue:
            self._wake()

    def _drain(self) -> None:
        while True:
            try:
                item = self.queue.popleft()
            except IndexError:
                return
            self.recent.append(header_key(item.header))
            self.delivered += 1
            self.callback(item)

    def _queued(self, header) -> bool:
        """An in-process item with this header waits in the queue (it was offered before its
        DDS publish, so it is delivered and the DDS copy is not)."""
        key = header_key(header)
        # list() copies the deque in one step, so a publisher appending meanwhile is harmless
        if any(header_key(item.header) == key for item in list(self.queue)):
            self.duplicates += 1
            return True
        return False

    def _from_dds(self, msg) -> None:
        if self.hub._publishers.get(self.topic_name):
            if header_key(msg.header) in self.recent:
                self.duplicates += 1
                return
            if self._queued(msg.header):
                return
        try:
            item = self.from_msg(msg)
        except ValueError as exc:
            self.bad += 1
            return self.on_error(msg.header, exc)
        self.delivered += 1
        self.callback(item)


class PolledSubscription:
    """A polled registration (see the module doc): ``callback(item, handed_over_monotonic_s)``
    runs in :meth:`drain`."""

    has_dds = False

    def __init__(self, hub: 'Hub', topic_name: str, qos, callback, depth: int, notify=None):
        self.hub = hub
        self.topic_name = topic_name
        self.qos = qos
        self.callback = callback
        self.notify = notify
        self.queue: collections.deque = collections.deque(maxlen=max(1, int(depth)))
        self.delivered = self.dropped = 0

    def offer(self, item) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append((item, time.monotonic()))

    def drain(self) -> int:
        """Deliver what is queued, oldest first, on this thread; how many."""
        n = 0
        while True:
            try:
                item, t = self.queue.popleft()
            except IndexError:
                return n
            self.delivered += 1
            n += 1
            self.callback(item, t)


class Hub:
    """The in-process registry of one rclpy context (see the module doc)."""

    def __init__(self):
        self._lock = threading.Lock()
        # Copy on write: publishers read these lists without the lock.
        self._subscribers: dict[str, list] = {}
        self._publishers: dict[str, int] = {}
        # node -> its publishers and subscriptions (a collected node's entry goes with it)
        self._by_node: 'weakref.WeakKeyDictionary[Any, list]' = weakref.WeakKeyDictionary()
        # node -> submit(callable): a task on the executor spinning it (wake_with)
        self._submitters: 'weakref.WeakKeyDictionary[Any, Callable]' = \
            weakref.WeakKeyDictionary()
        self._wakes: 'weakref.WeakKeyDictionary[Any, list]' = weakref.WeakKeyDictionary()

    def publisher(self, node, msg_type, topic: str, qos,
                  to_msg: Callable[[Any], Any] = lambda msg: msg) -> Publisher:
        """A publisher of ``topic`` for ``node``; ``to_msg(item)`` builds the DDS message
        (default: the item is the message)."""
        pub = Publisher(self, node, msg_type, topic, qos, to_msg)
        if pub.enabled:
            with self._lock:
                self._publishers[pub.topic_name] = self._publishers.get(pub.topic_name, 0) + 1
                self._by_node.setdefault(node, []).append(pub)
        return pub

    def subscription(self, node, msg_type, topic: str, qos, callback,
                     from_msg: Callable[[Any], Any] = lambda msg: msg, on_error=None,
                     callback_group=None) -> Subscription:
        """A subscription of ``topic`` for ``node``: ``callback(item)`` for in-process items
        and for ``from_msg(msg)`` of DDS messages; ``on_error(header, exc)`` where
        ``from_msg`` raises ValueError (default: :func:`skip_bad`)."""
        return Subscription(self, node, msg_type, topic, qos, callback, from_msg, on_error,
                            callback_group)

    def polled(self, node, topic: str, qos, callback, depth: int = 8,
               notify=None) -> PolledSubscription:
        """A polled subscription of ``topic`` (resolved for ``node``): the newest ``depth``
        hand-overs wait for ``drain()``."""
        sub = PolledSubscription(self, node.resolve_topic_name(topic), qos, callback, depth,
                                 notify)
        self._register(node, sub)
        return sub

    def has_publisher(self, node, topic: str) -> bool:
        """An in-process publisher of ``topic`` (resolved for ``node``) exists."""
        return _ENABLED and bool(self._publishers.get(node.resolve_topic_name(topic)))

    def endpoints(self, node) -> list:
        """The publishers and subscriptions ``node`` has registered, in order."""
        with self._lock:
            return list(self._by_node.get(node, []))

    def unsubscribe(self, node, sub) -> None:
        """Forget one subscription (a polled one, or a :class:`Subscription`, whose DDS side
        and guard condition are destroyed too)."""
        self._forget(sub)
        with self._lock:
            mine = self._by_node.get(node, [])
            if sub in mine:
                mine.remove(sub)
        if isinstance(sub, Subscription):
            if sub.wake is not None:
                sub.wake.close(node)
            node.destroy_subscription(sub.dds_subscription)

    def wake(self, node, callback, callback_group=None) -> Wake:
        """A :class:`Wake` of ``node`` running ``callback`` (on the node's executor)."""
        with self._lock:
            wake = Wake(self, node, callback, callback_group)
            self._wakes.setdefault(node, []).append(wake)
        return wake

    def wake_with(self, node, submit: Callable[[Callable[[], None]], Any]) -> None:
        """Wake ``node``'s subscriptions and wakes, present and later ones, with
        ``submit(callback)`` (a thread-safe executor's ``create_task``) instead of guard
        conditions, whose guard conditions are destroyed; queued items are submitted at once.
        Call it before the node spins on an executor that refuses guard conditions, and again
        for a new executor."""
        with self._lock:
            self._submitters[node] = submit
            subs = [e for e in self._by_node.get(node, []) if isinstance(e, Subscription)]
            wakes = list(self._wakes.get(node, []))
        for sub in subs:
            sub._use_submitter(node, submit)
        for wake in wakes:
            wake.use(node, submit)

    def forget_node(self, node) -> None:
        """Forget everything ``node`` registered."""
        with self._lock:
            entries = self._by_node.pop(node, [])
            self._submitters.pop(node, None)
            self._wakes.pop(node, None)
        for entry in entries:
            if isinstance(entry, Publisher):
                with self._lock:
                    if self._publishers.get(entry.topic_name):
                        self._publishers[entry.topic_name] -= 1
            else:
                self._forget(entry)

    def _register(self, node, sub) -> None:
        with self._lock:
            self._subscribers[sub.topic_name] = [*self._subscribers.get(sub.topic_name, []),
                                                 sub]
            self._by_node.setdefault(node, []).append(sub)

    def _forget(self, sub) -> None:
        with self._lock:
            subs = self._subscribers.get(sub.topic_name, [])
            if sub in subs:
                self._subscribers[sub.topic_name] = [s for s in subs if s is not sub]


_HUBS: 'weakref.WeakKeyDictionary[Any, Hub]' = weakref.WeakKeyDictionary()
_HUBS_LOCK = threading.Lock()


def hub(context) -> Hub:
    """The hub of ``context`` (a node's ``node.context``), created on first use."""
    with _HUBS_LOCK:
        found = _HUBS.get(context)
        if found is None:
            found = _HUBS[context] = Hub()
        return found
