"""The viewer's inputs: each topic taken as a polled in-process hand-over where a publisher of
it exists in this process, else through a DDS subscription, switched by :meth:`Feed.update`.

``callback(item, handed_over_s)`` serves both ways with the topic's item
(stewart_vision.ros.topics): polled, ``handed_over_s`` is the monotonic time of the hand-over
and the callback runs in :meth:`Feed.poll` on the caller's thread; through DDS it is None and
the callback runs on the node's executor. Drains and switches hold one lock, so a polled
input's callbacks never run on two threads at once; an item delivered one way is not
delivered again when the same header (stamp and frame_id) arrives the other way, as it can
around a switch. Why the view polls: docs/design/viewer-threading.md.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field
from typing import Any, Callable

from stewart_vision.ros import intra_process, topics


@dataclass
class _Input:
    kind: topics.TopicType
    topic: str
    qos: Any
    callback: Callable
    wanted: Callable[[], bool]
    polled: dict = field(default_factory=dict)
    # ('polled' | 'dds' | None, its handle), replaced as a whole: mode() reads it unlocked
    sub: tuple = (None, None)
    # (way, header key) of the last items delivered
    recent: collections.deque = field(default_factory=lambda: collections.deque(maxlen=16))


class Feed:
    """The inputs of ``node`` (see the module doc), drained in the order they were added."""

    def __init__(self, node, on_bad: Callable[[str, Exception], None] | None = None):
        self.node = node
        self.hub = intra_process.hub(node.context)
        self.on_bad = on_bad
        self._inputs: dict[Any, _Input] = {}
        self._lock = threading.RLock()

    def add(self, key, kind: topics.TopicType, topic: str, qos, callback,
            wanted: Callable[[], bool] = lambda: True, **polled) -> None:
        """Take ``topic`` as input ``key`` while ``wanted()``; ``polled`` (``depth``,
        ``notify``) goes to the polled hand-over. Subscribes at once."""
        with self._lock:
            self._inputs[key] = _Input(kind, topic, qos, callback, wanted, polled)
            self._switch(self._inputs[key])

    def mode(self, key) -> str | None:
        """'polled', 'dds' or None (not subscribed)."""
        found = self._inputs.get(key)
        return None if found is None else found.sub[0]

    def update(self) -> None:
        """Switch every input to what it should be now (call on the node's executor, so the
        subscriptions change between callbacks)."""
        with self._lock:
            for entry in self._inputs.values():
                self._switch(entry)

    def poll(self) -> None:
        """Drain every polled input, in the order they were added."""
        with self._lock:
            for entry in self._inputs.values():
                mode, handle = entry.sub
                if mode == 'polled':
                    handle.drain()

    def close(self) -> None:
        """Release every input (what a polled one holds is delivered first)."""
        with self._lock:
            for entry in self._inputs.values():
                old, entry.sub = entry.sub, (None, None)
                self._release(*old)

    def _switch(self, entry: _Input) -> None:
        want = None
        if entry.wanted():
            want = 'polled' if self.hub.has_publisher(self.node, entry.topic) else 'dds'
        old = entry.sub
        if want == old[0]:
            return
        if want == 'polled':
            handle = self.hub.polled(
                self.node, entry.topic, entry.qos,
                lambda item, now, e=entry: self._deliver(e, 'polled', item, now), **entry.polled)
        elif want == 'dds':
            handle = topics.subscribe_dds(
                self.node, entry.kind, entry.topic, entry.qos,
                lambda item, e=entry: self._deliver(e, 'dds', item, None), self._bad(entry.topic))
        else:
            handle = None
        entry.sub = (want, handle)
        self._release(*old)

    def _deliver(self, entry: _Input, way: str, item, now) -> None:
        key = intra_process.header_key(item.header)
        with self._lock:
            if (('dds' if way == 'polled' else 'polled'), key) in entry.recent:
                return
            entry.recent.append((way, key))
            entry.callback(item, now)

    def _release(self, mode, handle) -> None:
        """Release a replaced subscription (a polled one drained first: what was handed over
        before the switch)."""
        if mode == 'polled':
            self.hub.unsubscribe(self.node, handle)
            handle.drain()
        elif mode == 'dds':
            self.node.destroy_subscription(handle)

    def _bad(self, topic: str):
        if self.on_bad is None:
            return None
        return lambda header, exc: self.on_bad(topic, exc)
