"""The base of every stewart_vision node: rclpy's Node without a QoS event handler per
endpoint, and the incompatibilities those handlers would have logged as a diagnostic instead
(why: docs/design/base_node.md).

:class:`BaseNode` creates its endpoints without rclpy's two default QoS event handlers
(incompatible QoS, incompatible type), keeps a list of its endpoints, and
:meth:`BaseNode.qos_status` checks them against the ROS graph at most once a second
(``rclpy.qos.qos_check_compatible`` on each matched endpoint, and the message type; a topic
whose endpoint counts did not change keeps its findings, for up to 10 s): what the
default handlers would have logged once (a publisher "offering incompatible QoS", a
subscriber requesting what is not offered, another type on the topic) is a WARN status on
``/diagnostics`` for as long as it lasts, named after the topic, the other node and the policy.
A handler passed explicitly (``event_callbacks=``) is kept; a destroyed node also leaves the
intra-process registry;
the publishers of the images and results (:func:`qos_overridable`: ``<camera>/image_raw``,
``<camera>/marker``, ``pose``, ``leg_lengths``) take rclpy's QoS override parameters
(``qos_overrides./stewart/leg_lengths.publisher.reliability:=best_effort``; history, depth,
reliability, durability; read-only), on a copy of the profile they were given (rclpy writes
the overrides into the profile passed, which is shared by other endpoints);
``STEWART_VISION_EVENT_HANDLERS=1`` gives every endpoint rclpy's default handlers back (the
benchmark's comparison).
"""

from __future__ import annotations

import os
import time

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSCompatibility, QoSProfile, qos_check_compatible
from rclpy.qos_overriding_options import QoSOverridingOptions

from stewart_vision.monitoring.status import OK, WARN, Status

# How often the graph is queried (s): the check counts each topic's endpoints and reads the
# profiles of those whose counts changed; every FULL_CHECK_PERIOD_S it reads them all.
CHECK_PERIOD_S = 1.0
FULL_CHECK_PERIOD_S = 10.0


def _stock_handlers() -> bool:
    return os.environ.get('STEWART_VISION_EVENT_HANDLERS', '0') == '1'


# Publishers (relative names as the nodes create them) whose QoS a user may override.
QOS_OVERRIDE_TOPICS = ('pose', 'leg_lengths')
QOS_OVERRIDE_LEAVES = ('image_raw', 'marker')


def qos_overridable(topic: str) -> bool:
    """Whether a publisher of ``topic`` takes ``qos_overrides./<topic>.publisher.*``: the
    results ``pose`` and ``leg_lengths`` and each camera's ``image_raw`` and ``marker``."""
    return topic in QOS_OVERRIDE_TOPICS or topic.rsplit('/', 1)[-1] in QOS_OVERRIDE_LEAVES


def copy_qos(qos: QoSProfile) -> QoSProfile:
    """A new profile with every policy of ``qos``."""
    return QoSProfile(history=qos.history, depth=qos.depth, reliability=qos.reliability,
                      durability=qos.durability, lifespan=qos.lifespan, deadline=qos.deadline,
                      liveliness=qos.liveliness,
                      liveliness_lease_duration=qos.liveliness_lease_duration,
                      avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def type_name(msg_type) -> str:
    """'sensor_msgs/msg/Image' for sensor_msgs.msg.Image (the graph's spelling)."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class BaseNode(Node):
    """rclpy Node whose publishers and subscriptions have no default QoS event handlers; their
    incompatibilities are reported by :meth:`qos_status` (the Updater adds it as a task)."""

    def __init__(self, *args, **kwargs):
        self._endpoints: list[tuple[str, object]] = []     # ('publisher'|'subscription', entity)
        self._qos_checked_s = self._qos_full_s = -1e9
        self._qos_by_endpoint: dict = {}   # (kind, id, topic) -> ((pubs, subs), found)
        self._qos_status = Status(OK, 'no incompatible endpoints')
        super().__init__(*args, **kwargs)

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        if not _stock_handlers() and kwargs.get('event_callbacks') is None:
            kwargs['event_callbacks'] = PublisherEventCallbacks(use_default_callbacks=False)
        if kwargs.get('qos_overriding_options') is None and qos_overridable(topic):
            kwargs['qos_overriding_options'] = QoSOverridingOptions.with_default_policies()
        if kwargs.get('qos_overriding_options') is not None and isinstance(qos_profile,
                                                                           QoSProfile):
            # rclpy writes the overrides into the profile it is given: never a shared one.
            qos_profile = copy_qos(qos_profile)
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        self._endpoints.append(('publisher', pub))
        return pub

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        if not _stock_handlers() and kwargs.get('event_callbacks') is None:
            kwargs['event_callbacks'] = SubscriptionEventCallbacks(use_default_callbacks=False)
        sub = super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)
        self._endpoints.append(('subscription', sub))
        return sub

    def destroy_publisher(self, publisher) -> bool:
        self._forget(publisher)
        return super().destroy_publisher(publisher)

    def destroy_subscription(self, subscription) -> bool:
        self._forget(subscription)
        return super().destroy_subscription(subscription)

    def destroy_node(self):
        from stewart_vision.ros import intra_process
        intra_process.hub(self.context).forget_node(self)    # its in-process endpoints too
        return super().destroy_node()

    def _forget(self, entity) -> None:
        self._endpoints = [(k, e) for k, e in self._endpoints if e is not entity]

    def qos_problems(self) -> list[str]:
        """Every endpoint in the graph that cannot talk to one of ours, in words. Both
        profiles are the graph's (what the middleware reports for each endpoint), so defaults
        such as an unset liveliness lease compare like for like. A topic whose publisher and
        subscriber counts are those of the last look keeps that look's findings (counting is
        a few times cheaper than reading every endpoint's profile), except every
        FULL_CHECK_PERIOD_S, when every topic is read again."""
        now_s = time.monotonic()
        full = now_s - self._qos_full_s >= FULL_CHECK_PERIOD_S
        if full:
            self._qos_full_s = now_s
        problems, seen = [], {}
        for kind, entity in list(self._endpoints):
            try:
                topic = entity.topic_name
                counts = (self.count_publishers(topic), self.count_subscribers(topic))
            except Exception:  # noqa: BLE001 - an entity destroyed meanwhile
                continue
            key = (kind, id(entity), topic)     # an id may be reused by a new endpoint
            last = self._qos_by_endpoint.get(key)
            if full or last is None or last[0] != counts:
                try:
                    found = self._endpoint_problems(kind, entity, topic)
                except Exception:  # noqa: BLE001 - an entity destroyed meanwhile
                    continue
                last = (counts, found)
            seen[key] = last
            problems += last[1]
        self._qos_by_endpoint = seen
        return list(dict.fromkeys(problems))

    def _endpoint_problems(self, kind: str, entity, topic: str) -> list[str]:
        me = (self.get_name(), self.get_namespace())
        pubs = self.get_publishers_info_by_topic(topic)
        subs = self.get_subscriptions_info_by_topic(topic)
        same, others = (pubs, subs) if kind == 'publisher' else (subs, pubs)
        mine = [i for i in same if (i.node_name, i.node_namespace) == me]
        ours = type_name(entity.msg_type)
        problems = []
        for info in others:
            who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            if info.topic_type != ours:
                problems.append(f'{topic}: {who} uses {info.topic_type}, this node {ours}')
                continue
            for own in mine[:1]:
                pub_qos, sub_qos = ((own.qos_profile, info.qos_profile)
                                    if kind == 'publisher'
                                    else (info.qos_profile, own.qos_profile))
                try:
                    compatible, reason = qos_check_compatible(pub_qos, sub_qos)
                except Exception:  # noqa: BLE001 - a profile rclpy cannot judge
                    continue
                if compatible == QoSCompatibility.ERROR:
                    side = 'requests' if kind == 'publisher' else 'offers'
                    problems.append(f'{topic}: {who} {side} incompatible QoS '
                                    f'({_reasons(reason)}); no messages pass between them')
        return problems

    def qos_status(self, now_s: float | None = None) -> Status:
        """WARN naming each incompatible endpoint, else OK; the graph is queried at most every
        CHECK_PERIOD_S."""
        now_s = time.monotonic() if now_s is None else now_s
        if now_s - self._qos_checked_s >= CHECK_PERIOD_S:
            self._qos_checked_s = now_s
            problems = self.qos_problems()
            self._qos_status = (Status(WARN, '; '.join(problems),
                                       {'incompatible endpoints': len(problems)})
                                if problems else Status(OK, 'no incompatible endpoints'))
        return self._qos_status


def _reasons(text: str) -> str:
    """rclpy's 'ERROR: a;ERROR: b;' as 'a, b'."""
    parts = [p.strip() for p in text.split(';') if p.strip()]
    return ', '.join(p.split(':', 1)[1].strip() if p.startswith(('ERROR:', 'WARNING:')) else p
                     for p in parts)
