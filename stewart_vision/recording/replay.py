"""Replay of one camera from a rosbag2 bag: its recorded frames (image + camera_info, CDR as
recorded) in recorded order, and the timeline that maps recorded stamps onto the replaying
clock.

Time mapping. A recorded session's stamps lie in the past (or on an old sim clock), and the
estimator refuses stale stamps, so a replay re-stamps every frame: the bag's *origin* (the
earliest image stamp over all cameras in the bag) maps onto a *start* instant on the node
clock, and a frame recorded at stamp ``s`` is published at, and stamped with,
``start + (s - origin) / rate``. At ``rate`` 1 that is one constant offset: the intervals
between frames, within and across cameras, are exactly the recorded ones (to the ns), and a
result's recorded stamp is ``stamp - (start - origin)``. Every camera replaying the same bag
with the same start and rate therefore stays in the recorded order and phase. In one process
the cameras share the start (``shared_start_ns``); across processes, give them the same
start time.

Compressed images. A bag recorded with ``record --compressed`` holds
``<camera>/image_raw/compressed`` (sensor_msgs/CompressedImage, jpeg or png) instead of
``image_raw``; :class:`BagSource` then decodes each one (OpenCV) and gives it as the CDR of an
rgb8 sensor_msgs/Image with the recorded header, so what replays it sees a raw image either
way. The raw topic is used when the bag has both. A recorded image that does not decode is
skipped and counted (``undecodable``).

Bags from other drivers. ``topic`` names the image topic to replay whatever its name
(``/usb_cam/image_raw/compressed``, ``/camera1/image_raw``), and ``info_topic`` its
camera_info (default: ``camera_info`` beside it, as camera_info_manager publishes it). A bag
without camera_info replays too: its frames carry none (``info_cdr`` None) and
:meth:`BagSource.camera_info` is None, so the caller supplies the lens (the camera node's
camera_info_url / camera_info_file).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from stewart_vision.camera.model import CameraModel, camera_from_info_fields
from stewart_vision.geometry.pose import Pose
from stewart_vision.recording.bag_writer import bag_is_complete, typestore

IMAGE_TYPE = 'sensor_msgs/msg/Image'
COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
COMPRESSED_LEAF = 'image_raw/compressed'
INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'


class BagError(ValueError):
    """A bag that cannot be replayed, with one line saying why."""


@dataclass(frozen=True)
class RecordedFrame:
    """One recorded frame: its header stamp (ns, as recorded) and the CDR of its
    sensor_msgs/Image and of the camera_info that goes with it (None: the bag has none)."""
    stamp_ns: int
    image_cdr: bytes
    info_cdr: bytes | None


def _header_stamp_ns(store, raw: bytes, msgtype: str) -> int:
    msg = store.deserialize_cdr(raw, msgtype)
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _named_topic(connections, topic: str, msgtypes: tuple[str, ...], path, what: str):
    """The connections of ``topic`` (a leading slash optional) whose type is one of
    ``msgtypes``; BagError listing the bag's topics of those types when there is none."""
    want = '/' + topic.strip().lstrip('/')
    matches = [c for c in connections if c.topic == want and c.msgtype in msgtypes]
    if not matches:
        have = sorted({c.topic for c in connections if c.msgtype in msgtypes})
        raise BagError(f'bag {path} has no {what} topic {want} (its {what} topics: '
                       f'{", ".join(have) or "none"})')
    return matches


def camera_info_beside(image_topic: str) -> str:
    """The camera_info topic a driver publishes beside ``image_topic``:
    ``/usb_cam/image_raw/compressed`` and ``/usb_cam/image_raw`` -> ``/usb_cam/camera_info``."""
    topic = '/' + image_topic.strip().lstrip('/')
    if topic.endswith(f'/{COMPRESSED_LEAF}'):
        topic = topic[:-len('/compressed')]
    return topic.rsplit('/', 1)[0] + '/camera_info'


def _find_topic(connections, camera: str, leaf: str, msgtype: str, namespace: str):
    want = f'{namespace.rstrip("/")}/{camera}/{leaf}'
    matches = [c for c in connections if c.topic == want and c.msgtype == msgtype]
    if not matches:
        matches = [c for c in connections
                   if c.topic.endswith(f'/{camera}/{leaf}') and c.msgtype == msgtype]
    topics = sorted({c.topic for c in matches})
    if len(topics) > 1:
        raise BagError(f'the bag has {topics} for {camera}; record one namespace per bag')
    return [c for c in matches if c.topic == topics[0]] if topics else []


class BagSource:
    """One camera's recorded frames from a bag (rosbags reader; no rclpy): a
    :class:`~stewart_vision.camera.sources.Source` whose frames are :class:`RecordedFrame`
    (the messages as recorded, to publish as they are).

    Args:
        path: the bag directory (metadata.yaml + .mcap).
        camera: camera name; its topics are ``<namespace>/<camera>/image_raw`` and
            ``.../camera_info`` (else the bag's only ``*/<camera>/image_raw``).
        namespace: the namespace the camera was recorded in.
        topic: the image topic to replay instead (Image or CompressedImage; another
            driver's name), '' for the camera's own.
        info_topic: its CameraInfo topic; '' for the one beside ``topic`` (when the bag has
            it), or the camera's own.

    Raises:
        BagError: missing or unreadable bag, no images for this camera, or a ``topic`` or
        ``info_topic`` the bag does not have.
    """

    def __init__(self, path: str | os.PathLike, camera: str, namespace: str = '/stewart',
                 topic: str = '', info_topic: str = ''):
        from rosbags.rosbag2 import Reader
        self.path = Path(path)
        if not str(path):
            raise BagError('backend bag needs bag.path (a bag directory written by record)')
        if not self.path.exists():
            raise BagError(f'bag {self.path} does not exist')
        if self.path.is_dir() and not bag_is_complete(self.path) and any(
                self.path.glob('*.mcap')):
            raise BagError(f'bag {self.path} has no metadata.yaml (its recorder was killed?): '
                           f'repair it with `record --repair {self.path}`')
        self.camera = camera
        self._store = typestore()
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds
            raise BagError(f'cannot read bag {self.path}: {exc}') from None
        conns = self._reader.connections
        self.undecodable = 0
        try:
            self._pick_topics(conns, camera, namespace, topic, info_topic)
        except BagError:
            self.close()
            raise
        self.frame_count = sum(c.msgcount for c in self._images)
        if not self.frame_count:
            topics = sorted({c.topic for c in conns})
            self.close()
            raise BagError(f'bag {self.path} has no images of {camera} (topics: {topics})')
        self.image_topic = self._images[0].topic
        poses = _find_topic(conns, camera, 'camera_pose', POSE_TYPE, namespace)
        self.pose_cdr = None      # the recorded camera_pose (PoseStamped CDR), if any
        for _, _, raw in (self._reader.messages(connections=poses) if poses else ()):
            self.pose_cdr = bytes(raw)      # (no connections would read every topic)
        self.origin_ns = self._origin_ns(conns)
        self._camera: CameraModel | None = None
        self._next = None

    def _pick_topics(self, conns, camera, namespace, topic, info_topic) -> None:
        if topic:
            self._images = _named_topic(conns, topic, (IMAGE_TYPE, COMPRESSED_TYPE),
                                        self.path, 'image')
            self._image_type = self._images[0].msgtype
        else:
            self._images = _find_topic(conns, camera, 'image_raw', IMAGE_TYPE, namespace)
            self._image_type = IMAGE_TYPE
            if not sum(c.msgcount for c in self._images):
                compressed = _find_topic(conns, camera, COMPRESSED_LEAF, COMPRESSED_TYPE,
                                         namespace)
                if sum(c.msgcount for c in compressed):
                    self._images, self._image_type = compressed, COMPRESSED_TYPE
        if info_topic:
            self._infos = _named_topic(conns, info_topic, (INFO_TYPE,), self.path,
                                       'camera_info')
        elif topic:
            beside = camera_info_beside(topic)
            self._infos = [c for c in conns if c.topic == beside and c.msgtype == INFO_TYPE]
        else:
            self._infos = _find_topic(conns, camera, 'camera_info', INFO_TYPE, namespace)
        # The topic camera_info is read from ('' when the bag has none for this camera).
        self.info_topic = self._infos[0].topic if sum(c.msgcount for c in self._infos) else ''

    def _origin_ns(self, conns) -> int:
        """The earliest image stamp over every camera in the bag (shared by all cameras)."""
        first = []
        for conn in (c for c in conns if c.msgtype == IMAGE_TYPE or (
                c.msgtype == COMPRESSED_TYPE and c.topic.endswith(f'/{COMPRESSED_LEAF}'))):
            for _, _, raw in self._reader.messages(connections=[conn]):
                first.append(_header_stamp_ns(self._store, raw, conn.msgtype))
                break
        return min(first)

    def _image_cdr(self, raw: bytes) -> bytes | None:
        """The recorded image as sensor_msgs/Image CDR: as recorded, or a compressed one
        decoded to rgb8 (None, counted, when it does not decode)."""
        if self._image_type == IMAGE_TYPE:
            return raw
        from stewart_vision.recording.image_codec import decode
        msg = self._store.deserialize_cdr(raw, COMPRESSED_TYPE)
        try:
            rgb = decode(msg.format, msg.data)
        except ValueError:
            self.undecodable += 1
            return None
        image = self._store.types[IMAGE_TYPE](
            header=msg.header, height=rgb.shape[0], width=rgb.shape[1], encoding='rgb8',
            is_bigendian=0, step=rgb.shape[1] * 3, data=rgb.reshape(-1))
        return bytes(self._store.serialize_cdr(image, IMAGE_TYPE))

    def frames(self) -> Iterator[RecordedFrame]:
        """The camera's frames in recorded order, each with the camera_info of its stamp (or
        the latest one before it); without camera_info in the bag, each with ``info_cdr``
        None."""
        if not self.info_topic:
            for conn, _, raw in self._reader.messages(connections=self._images):
                cdr = self._image_cdr(bytes(raw))
                if cdr is not None:
                    yield RecordedFrame(_header_stamp_ns(self._store, raw, self._image_type),
                                        cdr, None)
            return
        info_ids = {c.id for c in self._infos}
        pending, last_info = None, None
        for conn, _, raw in self._reader.messages(connections=self._images + self._infos):
            if conn.id in info_ids:
                stamp = _header_stamp_ns(self._store, raw, INFO_TYPE)
                last_info = bytes(raw)
                if pending is not None and pending[0] == stamp:
                    if pending[1] is not None:
                        yield RecordedFrame(pending[0], pending[1], last_info)
                    pending = None
                continue
            if pending is not None and last_info is not None and pending[1] is not None:
                yield RecordedFrame(pending[0], pending[1], last_info)
            pending = (_header_stamp_ns(self._store, raw, self._image_type),
                       self._image_cdr(bytes(raw)))
        if pending is not None and last_info is not None and pending[1] is not None:
            yield RecordedFrame(pending[0], pending[1], last_info)

    def next_frame(self) -> RecordedFrame | None:
        """The next recorded frame (in recorded order; its ``stamp_ns`` as recorded), None at
        the end of the bag."""
        if self._next is None:
            self._next = self.frames()
        return next(self._next, None)

    def recorded_pose(self) -> Pose | None:
        """The recorded camera_pose (T_base_optical), None when the bag has none."""
        if self.pose_cdr is None:
            return None
        p = self._store.deserialize_cdr(self.pose_cdr, POSE_TYPE).pose
        return Pose([p.position.x, p.position.y, p.position.z],
                    [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])

    def camera_info(self) -> CameraModel | None:
        """The camera of the bag's first camera_info, with the recorded camera_pose if any;
        None when the bag has no camera_info for this camera."""
        if self._camera is None and self.info_topic:
            frames = self.frames()
            first = next(frames, None)
            frames.close()
            if first is None:
                return None
            info = self._store.deserialize_cdr(first.info_cdr, INFO_TYPE)
            self._camera = camera_from_info_fields(self.camera, info.width, info.height,
                                                   info.k, info.d, self.recorded_pose())
        return self._camera

    def close(self) -> None:
        frames, self._next = getattr(self, '_next', None), None
        if frames is not None:
            try:
                frames.close()
            except ValueError:      # running on the replay thread: closing the reader ends it
                pass
        if getattr(self, '_reader', None) is not None:
            self._reader.close()
            self._reader = None


@dataclass(frozen=True)
class ReplayTimeline:
    """Recorded stamps -> replay stamps: ``start + (recorded - origin) / rate`` (ns)."""
    origin_ns: int
    start_ns: int
    rate: float = 1.0

    def __post_init__(self):
        if not self.rate > 0:
            raise ValueError(f'replay rate must be > 0, got {self.rate}')

    def replay_ns(self, recorded_ns: int) -> int:
        offset = recorded_ns - self.origin_ns
        if self.rate == 1.0:
            return self.start_ns + offset
        return self.start_ns + int(round(offset / self.rate))

    def recorded_ns(self, replay_ns: int) -> int:
        """The inverse (exact at rate 1; within 1 ns otherwise)."""
        offset = replay_ns - self.start_ns
        if self.rate == 1.0:
            return self.origin_ns + offset
        return self.origin_ns + int(round(offset * self.rate))


_SHARED_STARTS: dict[str, int] = {}


def shared_start_ns(bag_path: str | os.PathLike, proposed_ns: int) -> int:
    """The replay start of ``bag_path`` in this process: the first caller's proposal, so the
    cameras of one pipeline process replay one bag on one timeline."""
    return _SHARED_STARTS.setdefault(os.path.realpath(bag_path), int(proposed_ns))
