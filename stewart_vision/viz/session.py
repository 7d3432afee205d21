"""A recorded session read back from a rosbag2 bag (MCAP or SQLite storage), with rosbags.

:func:`load_session` pulls out what the report plots, as numpy arrays keyed by the messages'
header stamps (ns) and the times the recorder received them (ns, the bag's log time). Topics
are found by their names relative to any namespace (``.../leg_lengths``,
``.../ground_truth/leg_lengths``, ``.../pose``, ``.../ground_truth/pose``,
``.../<camera>/marker``, ``/diagnostics``), so a bag of ``/stewart_2`` reads as well.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Series:
    """Messages of one topic: header stamps and receive times (ns), values (N, k)."""

    stamps_ns: np.ndarray
    received_ns: np.ndarray
    values: np.ndarray

    @staticmethod
    def empty(width: int) -> 'Series':
        return Series(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, width)))

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def by_stamp(self) -> dict[int, np.ndarray]:
        return {int(s): v for s, v in zip(self.stamps_ns, self.values)}


@dataclass
class DiagnosticRecord:
    received_ns: int
    name: str
    level: int
    message: str
    values: dict


@dataclass
class Session:
    path: str
    topics: dict[str, str]                 # topic -> message type
    legs: Series                           # leg extensions (m)
    truth_legs: Series
    poses: Series                          # x, y, z (m), qx, qy, qz, qw
    truth_poses: Series
    markers: dict[str, Series]             # per camera: 1.0 found (4 corners), 0.0 empty
    diagnostics: list[DiagnosticRecord] = field(default_factory=list)
    frame_received_ns: dict[int, int] = field(default_factory=dict)   # stamp -> first record
    camera_info_received_ns: dict[int, int] = field(default_factory=dict)  # stamp -> last one

    @property
    def start_ns(self) -> int:
        times = [s.received_ns[0] for s in (self.legs, self.poses, *self.markers.values())
                 if len(s)]
        times += [d.received_ns for d in self.diagnostics[:1]]
        return int(min(times)) if times else 0

    def latency(self) -> tuple[np.ndarray, np.ndarray, str]:
        """(receive time of each leg-length message (ns), latency (s), what it measures).

        Stamps on the wall clock (real cameras): receive time minus stamp. Stamps in sim time:
        receive time minus that of the frame set's last camera_info (the moment its last camera
        published, as the live status line measures), or of the first message with that stamp
        when the bag has no camera_info."""
        legs = self.legs
        if not len(legs):
            return np.zeros(0), np.zeros(0), 'no leg lengths in the bag'
        offset = np.median(legs.received_ns - legs.stamps_ns) * 1e-9
        if -1.0 < offset < 10.0:
            return (legs.received_ns, (legs.received_ns - legs.stamps_ns) * 1e-9,
                    'receive time in the bag minus the images\' stamp')
        ref, what = self.frame_received_ns, 'the first message of its frame set'
        if self.camera_info_received_ns:
            ref, what = self.camera_info_received_ns, 'its frame set\'s last camera_info'
        keep = [i for i, s in enumerate(legs.stamps_ns) if int(s) in ref]
        first = np.array([ref[int(legs.stamps_ns[i])] for i in keep], dtype=np.int64)
        return (legs.received_ns[keep], (legs.received_ns[keep] - first) * 1e-9,
                f'receive time in the bag minus that of {what} (stamps are sim time)')


def deserialize_cdr(typestore, raw: bytes, typename: str):
    """A CDR message, tolerating trailing bytes: rclpy's serialize_message (rmw_fastrtps) can
    hand out a buffer a few bytes longer than the message, which rosbags' strict
    ``deserialize_cdr`` refuses as a size mismatch."""
    from rosbags.serde import SerdeError
    try:
        return typestore.deserialize_cdr(raw, typename)
    except SerdeError as exc:
        if 'size mismatch' not in str(exc):
            raise
    msgdef = typestore.get_msgdef(typename)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    return func(raw[4:], 0, msgdef.cls, typestore)[0]


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _series(rows, width) -> Series:
    if not rows:
        return Series.empty(width)
    s, r, v = zip(*rows)
    return Series(np.array(s, np.int64), np.array(r, np.int64), np.array(v, float))


def load_session(path: str) -> Session:
    """Read a bag directory (or a single .mcap file's folder); ValueError when it is none."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not os.path.exists(path):
        raise ValueError(f'no bag at {path}')
    typestore = get_typestore(Stores.ROS2_JAZZY)
    rows = {'legs': [], 'truth_legs': [], 'poses': [], 'truth_poses': []}
    markers, diagnostics, frames, infos = {}, [], {}, {}
    try:
        reader = AnyReader([Path(path)], default_typestore=typestore)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
        raise ValueError(f'cannot read {path} as a rosbag2 bag: {exc}') from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        wanted = []
        for c in reader.connections:
            t = c.topic
            if (t.endswith('/leg_lengths') and c.msgtype.endswith('JointState')) or \
                    (t.endswith('/pose') and c.msgtype.endswith('PoseStamped')) or \
                    (t.endswith('/marker') and c.msgtype.endswith('PolygonStamped')) or \
                    (t == '/diagnostics') or t.endswith('/camera_info'):
                wanted.append(c)
        for conn, received, raw in reader.messages(connections=wanted):
            msg = deserialize_cdr(typestore, raw, conn.msgtype)
            t = conn.topic
            if t == '/diagnostics':
                for s in msg.status:
                    level = s.level if isinstance(s.level, int) else int.from_bytes(
                        bytes(s.level), 'little')
                    diagnostics.append(DiagnosticRecord(received, s.name, int(level),
                                                        s.message,
                                                        {kv.key: kv.value for kv in s.values}))
                continue
            stamp = _stamp(msg)
            if t.endswith('/camera_info') or t.endswith('ground_truth/pose') or \
                    t.endswith('/marker'):
                frames[stamp] = min(frames.get(stamp, received), received)
            if t.endswith('/camera_info'):
                infos[stamp] = max(infos.get(stamp, received), received)
                continue
            truth = t.endswith('ground_truth/leg_lengths') or t.endswith('ground_truth/pose')
            if t.endswith('/leg_lengths'):
                rows['truth_legs' if truth else 'legs'].append(
                    (stamp, received, list(msg.position)[:6]))
            elif t.endswith('/pose'):
                p, q = msg.pose.position, msg.pose.orientation
                rows['truth_poses' if truth else 'poses'].append(
                    (stamp, received, [p.x, p.y, p.z, q.x, q.y, q.z, q.w]))
            elif t.endswith('/marker'):
                camera = t.rsplit('/', 2)[-2]
                markers.setdefault(camera, []).append(
                    (stamp, received, [1.0 if len(msg.polygon.points) == 4 else 0.0]))
    finally:
        reader.close()
    return Session(path, topics, _series(rows['legs'], 6), _series(rows['truth_legs'], 6),
                   _series(rows['poses'], 7), _series(rows['truth_poses'], 7),
                   {c: _series(v, 1) for c, v in sorted(markers.items())}, diagnostics, frames,
                   infos)
