"""Viewer node: the platform for people to look at, in Foxglove and in RViz.

Subscribes ``pose``, ``leg_lengths``, ``ground_truth/pose`` and ``ground_truth/leg_lengths``
(when a simulator publishes them), and per camera ``camera_info``, ``camera_pose``,
``marker`` and, only while a Foxglove client watches that camera, ``image_raw``. Pose,
markers, camera_info, leg lengths and images are taken in-process
(stewart_vision.ros.intra_process) where the graph shares the process, so the publishers build
no message for the view, and they are *polled* there (no executor wake; the worker drains
them when a set's leg lengths arrive, that is in the loop's gap before the next set, and at
least every 50 ms; of the images only the newest is kept): woken for each of them, the view
cost the loop about 1 ms per message (bench_viewer). Each 0.25 s the node checks whether an
in-process publisher exists for each of these topics and switches between the polled
hand-over and a DDS subscription (while polled, a second publisher of the topic in another
process does not reach the view).

Publishes, stamped with the pose's stamp, at most ``scene_rate_hz``:
``platform_markers`` (visualization_msgs/MarkerArray: the scene of stewart_vision.viz.scene,
while subscribed),
``transforms/plate`` (geometry_msgs/TransformStamped base_link -> plate) and
``transforms/<camera>`` (base_link -> <camera>_optical_frame), both while subscribed; where
tf2_msgs is installed also
``/tf`` (the plate) and ``/tf_static`` (the cameras).

With ``foxglove`` (the default) it serves a Foxglove WebSocket on 127.0.0.1:``foxglove_port``
(never another interface): ``/scene`` (foxglove.SceneUpdate), ``/tf`` (foxglove.FrameTransforms),
``/<camera>/image`` (JPEG foxglove.CompressedImage with the detector's corners drawn, at most
``image_rate_hz``, scaled down to ``image_max_width``; the cameras take turns, one encoding
at a time, spread evenly over time), and the plottable JSON series ``/legs`` (extension_mm,
stroke_use, error_mm against ground truth) and ``/latency`` (latency_ms, fps per camera).

Diagnostics (``/diagnostics``, every 0.25 s): ``viewer: view`` WARN while no new pose arrives.

The callbacks only keep the latest messages; a worker thread of its own builds and sends
everything, so a slow client or a busy view drops updates and never delays the pipeline.
(The worker keeps the process's CPU priority: at nice 19 it measured slower, for it can be
kept off a core while it holds the interpreter lock the loop waits for.)
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.geometry.platform import load_platform
from stewart_vision.monitoring.live_status import LiveStatus
from stewart_vision.ros.conversions import camera_from_info, msg_to_pose, ns_to_stamp, stamp_to_ns
from stewart_vision.monitoring.status import OK, WARN, Status
from stewart_vision.ros import intra_process, topics
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros.parameter_spec import Param
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.shared_params import PLATFORM_FILE, cameras_param, check_camera_names
from stewart_vision.viz.image_turns import ImageTurns
from stewart_vision.viz.scene import Entity, SceneBuilder, frames

try:                                   # not installable from the registries here
    from tf2_msgs.msg import TFMessage
except ImportError:                    # pragma: no cover - depends on the ROS install
    TFMessage = None

HOST = '127.0.0.1'
SPECS = (
    cameras_param('Cameras to show'),
    PLATFORM_FILE,
    Param('foxglove', True, 'Serve the Foxglove WebSocket on 127.0.0.1'),
    Param('foxglove_port', 8765, 'Port of the Foxglove WebSocket (0: any free port)',
          min_value=0, max_value=65535),
    Param('scene_rate_hz', 10.0, 'Most scene updates per second (Foxglove scene, '
          'platform_markers, transforms)', min_value=0.1, max_value=100.0, unit='Hz'),
    Param('image_rate_hz', 5.0, 'Most images per camera per second sent to Foxglove',
          min_value=0.1, max_value=30.0, unit='Hz'),
    Param('image_max_width', 640, 'Foxglove images wider than this are scaled down to it '
          '(0: full size)', min_value=0, max_value=8192, unit='px'),
    Param('jpeg_quality', 80, 'JPEG quality of the Foxglove images', min_value=10,
          max_value=100),
)
SUMMARY = 'viewer: the platform in Foxglove (WebSocket on 127.0.0.1) and as RViz markers.'
_RECENT = 50          # stamps kept to pair poses, legs, truth and markers
AFTER_SET_S = 0.002   # the worker's pause after a set's leg lengths (see _run)


def _remember(store: OrderedDict, key, value) -> None:
    store[key] = value
    while len(store) > _RECENT:
        store.popitem(last=False)


def _pose_or_none(msg: PoseStamped):
    """The message's pose; None for one that is no pose (non-finite, zero quaternion): the
    view shows nothing rather than stop."""
    try:
        return msg_to_pose(msg.pose)
    except ValueError:
        return None


_MARKER_TYPES = {'cube': Marker.CUBE, 'cylinder': Marker.CYLINDER, 'sphere': Marker.SPHERE,
                 'lines': Marker.LINE_LIST, 'arrow': Marker.ARROW,
                 'text': Marker.TEXT_VIEW_FACING}


def marker_array(entities: list[Entity], stamp) -> MarkerArray:
    """The scene as RViz markers: namespace = entity id, one marker per primitive, after a
    DELETEALL so that entities no longer in the scene disappear."""
    from geometry_msgs.msg import Point
    from stewart_vision.ros.conversions import pose_to_msg
    out = MarkerArray()
    out.markers.append(Marker(action=Marker.DELETEALL))
    for entity in entities:
        for index, prim in enumerate(entity.primitives):
            m = Marker()
            m.header.stamp, m.header.frame_id = stamp, entity.frame_id
            m.ns, m.id, m.type, m.action = entity.id, index, _MARKER_TYPES[prim.kind], Marker.ADD
            m.pose = pose_to_msg(prim.pose)
            m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in prim.rgba)
            if prim.kind == 'lines':
                m.scale.x = float(prim.size[0])
                m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in prim.points]
            elif prim.kind == 'arrow':
                m.scale.x, m.scale.y, m.scale.z = (float(prim.size[0]), float(prim.size[1]),
                                                   2.5 * float(prim.size[1]))
            elif prim.kind == 'text':
                m.scale.z = float(prim.size[0])
                m.text = prim.text
            else:
                m.scale.x, m.scale.y, m.scale.z = (float(v) for v in prim.size)
            out.markers.append(m)
    return out


def transform_msg(child: str, pose, stamp, parent: str = 'base_link') -> TransformStamped:
    t = TransformStamped()
    t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
        float(v) for v in pose.position)
    q = pose.quaternion
    (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
     t.transform.rotation.w) = (float(v) for v in q)
    return t


def overlay_image(image: np.ndarray, corners, max_width: int = 0) -> np.ndarray:
    """The detector's overlay (draw_overlay) from the published corners alone, on the image
    scaled down to ``max_width`` pixels where it is wider (0: full size); the area it prints
    is the full-size image's."""
    import cv2
    from stewart_vision.detection.config import DetectionStatus, MarkerDetection
    from stewart_vision.geometry.polygon import polygon_area_centroid
    from stewart_vision.viz.overlay import draw_overlay
    image = np.ascontiguousarray(image)
    scale = 1.0
    if max_width and image.ndim >= 2 and image.shape[1] > max_width:
        scale = max_width / image.shape[1]
        size = (int(max_width), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    if corners is None or len(corners) != 4:
        det = MarkerDetection(DetectionStatus.NOT_FOUND, None, None, float('nan'), None,
                              np.zeros((0, 2)), (), 'no marker in this frame'
                              if corners is not None else 'no marker message for this frame')
    else:
        area, centroid = polygon_area_centroid(corners)
        # to the scaled image's pixels (pixel centres at integers)
        c, centroid = ((np.asarray(v, dtype=float) + 0.5) * scale - 0.5
                       for v in (corners, centroid))
        det = MarkerDetection(DetectionStatus.FOUND, c, centroid, abs(float(area)),
                              None, np.zeros((0, 2)), (), '')
    return draw_overlay(image, det)


class ViewerNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('viewer', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.cameras = check_camera_names(self.p['cameras'], self.platform)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._hub = intra_process.hub(self.context)
        self.status = LiveStatus(self.cameras)
        self._image_turns = ImageTurns(self.cameras, self.p['image_rate_hz'])
        self.scene = SceneBuilder(self.platform)
        self._models_key, self._models = None, {}
        self.poses, self.truth_poses = OrderedDict(), OrderedDict()
        self.legs, self.truth_legs = OrderedDict(), OrderedDict()
        self.frame_wall = OrderedDict()        # stamp -> monotonic time of its last camera
        self.markers = {c: OrderedDict() for c in self.cameras}
        self.infos, self.camera_poses, self.images = {}, {}, {}
        self._legs_pending = []
        self._latest_pose_stamp = None
        self.scenes_sent = self.images_sent = 0
        self.marker_pub = self.create_publisher(MarkerArray, 'platform_markers', RESULT_QOS)
        self.plate_tf_pub = self.create_publisher(TransformStamped, 'transforms/plate',
                                                  RESULT_QOS)
        self.camera_tf_pubs = {c: self.create_publisher(TransformStamped, f'transforms/{c}',
                                                        RESULT_QOS) for c in self.cameras}
        self.tf_pub = self.tf_static_pub = None
        self._static_sent = None
        if TFMessage is not None:
            self.tf_pub = self.create_publisher(TFMessage, '/tf', 10)
            self.tf_static_pub = self.create_publisher(TFMessage, '/tf_static', LATCHED_QOS)
        # Markers, camera_info, pose, leg lengths and images come in-process where the graph
        # shares the process (the publishers then build no message for the view), through DDS
        # otherwise (see _update_hot_subscriptions and _update_image_subscriptions).
        self.create_subscription(PoseStamped, 'ground_truth/pose', lambda m: self._keep(
            self.truth_poses, stamp_to_ns(m.header.stamp), _pose_or_none(m)), RESULT_QOS)
        self.create_subscription(JointState, 'ground_truth/leg_lengths', self._on_truth_legs,
                                 RESULT_QOS)
        for cam in self.cameras:
            self.create_subscription(PoseStamped, f'{cam}/camera_pose',
                                     lambda m, c=cam: self._keep_camera_pose(c, m), LATCHED_QOS)
        # Polled in-process or a DDS subscription: per camera, marker and camera_info ...
        self._hot = {}
        for cam in self.cameras:
            self._hot[f'{cam}/marker'] = (topics.MARKER, RESULT_QOS, (
                lambda m, now=None, c=cam: self._on_marker(c, m)))
            self._hot[f'{cam}/camera_info'] = (topics.CAMERA_INFO, SENSOR_QOS, (
                lambda m, now=None, c=cam: self._on_info(c, m, now)))
        # ... then the set's pose and leg lengths (one poll drains in this order).
        self._hot['pose'] = (topics.ESTIMATE, RESULT_QOS,
                             lambda m, now=None: self._on_pose(m, now))
        self._hot['leg_lengths'] = (topics.LEGS, RESULT_QOS,
                                    lambda m, now=None: self._on_legs(m, now))
        self._hot_subs = {}             # topic -> ('polled' | 'dds', handle)
        self._update_hot_subscriptions()
        self._image_subs = {}
        self.server = self.fox = None
        if self.p['foxglove']:
            self._start_foxglove()
        # Steady clock: the checks run while sim time stands still too.
        self.create_timer(0.25, self._update_subscriptions,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._last_pose_wall = None
        self.diagnostics = Updater(self)
        self.diagnostics.add('view', self._view_status)
        self._worker = threading.Thread(target=self._run, name='viewer_worker', daemon=True)
        self._worker.start()

    def _view_status(self, now_s: float) -> Status:
        """OK while poses arrive; WARN when the view has had nothing new for a second (the
        estimator's own diagnostics say why)."""
        values = {'scenes_sent': self.scenes_sent, 'images_sent': self.images_sent,
                  'foxglove': '' if self.server is None else f'ws://{HOST}:{self.server.port}'}
        last = self._last_pose_wall
        if last is None:
            return Status(WARN, 'no pose to show yet', values)
        if now_s - last > 1.0:
            return Status(WARN, f'no new pose for {now_s - last:.1f} s', values)
        return Status(OK, 'showing the estimated pose', values)

    # -- Foxglove ----------------------------------------------------------------------------
    def _start_foxglove(self) -> None:
        import foxglove
        from foxglove.channels import (CompressedImageChannel, FrameTransformsChannel,
                                       SceneUpdateChannel)
        from stewart_vision.viz.foxglove_scene import (LATENCY_TOPIC, LEGS_TOPIC, SCENE_TOPIC,
                                                       TF_TOPIC, image_topic)
        # The channels close when their context is collected: the node keeps it.
        self._fox_context = ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name='stewart_vision', host=HOST,
                                                port=int(self.p['foxglove_port']), context=ctx)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise ValueError(f'cannot serve Foxglove on {HOST}:{self.p["foxglove_port"]}: '
                             f'{exc} (is another viewer running? set foxglove_port)') from None
        number = {'type': 'number'}
        six = {'type': 'array', 'items': number, 'minItems': 6, 'maxItems': 6}
        self.fox = {
            'scene': SceneUpdateChannel(SCENE_TOPIC, context=ctx),
            'tf': FrameTransformsChannel(TF_TOPIC, context=ctx),
            'images': {c: CompressedImageChannel(image_topic(c), context=ctx)
                       for c in self.cameras},
            'legs': foxglove.Channel(LEGS_TOPIC, context=ctx, schema={
                'type': 'object', 'properties': {
                    'stamp': number, 'extension_mm': six, 'stroke_use': six,
                    'error_mm': {'type': ['array', 'null'], 'items': number}}}),
            'latency': foxglove.Channel(LATENCY_TOPIC, context=ctx, schema={
                'type': 'object', 'properties': {'stamp': number, 'latency_ms': number,
                                                 'fps': {'type': 'object'}}}),
        }
        self.get_logger().info(f'Foxglove: open ws://{HOST}:{self.server.port} in the '
                               'Foxglove app (Open connection -> Foxglove WebSocket)')

    @property
    def foxglove_port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    def _poll(self) -> None:
        """Drain the polled hand-overs in ``_hot`` order (camera_info before the leg lengths
        it times), whatever order the switches registered them in, then the images."""
        subs = dict(self._hot_subs)
        for topic in self._hot:
            kind, handle = subs.get(topic, (None, None))
            if kind == 'polled':
                handle.drain()
        for kind, handle in list(self._image_subs.values()):
            if kind == 'polled':
                handle.drain()

    def _update_subscriptions(self) -> None:
        self._update_hot_subscriptions()
        if self.fox is not None:
            self._update_image_subscriptions()

    def _update_hot_subscriptions(self) -> None:
        """The ``_hot`` topics: polled while an in-process publisher exists, else a DDS
        subscription (runs on the node's executor, between callbacks)."""
        for topic, (kind, qos, callback) in self._hot.items():
            want = 'polled' if self._hub.has_publisher(self, topic) else 'dds'
            self._switch(self._hot_subs, topic, want, kind, topic, qos, callback,
                         notify=self._wake.set if topic == 'leg_lengths' else None)

    def _update_image_subscriptions(self) -> None:
        """Subscribe a camera's images only while a Foxglove client watches them: polled
        (the newest one, depth 1: no executor wake per image) where an in-process publisher
        exists, else a DDS subscription (runs on the node's executor, so subscriptions change
        between callbacks)."""
        for cam, channel in self.fox['images'].items():
            topic = f'{cam}/image_raw'
            want = None
            if channel.has_sinks():
                want = 'polled' if self._hub.has_publisher(self, topic) else 'dds'
            self._switch(self._image_subs, cam, want, topics.FRAME, topic, SENSOR_QOS,
                         lambda m, now=None, c=cam: self._keep_image(c, m), depth=1)
            if want is None:
                with self._lock:
                    self.images.pop(cam, None)

    def _switch(self, subs: dict, key, want, kind, topic, qos, callback,
                **polled) -> None:
        """Make ``subs[key]`` a ``want`` ('polled' with ``polled`` options, 'dds', or None:
        none) subscription of ``topic``, then release the one it replaces (a polled one
        drained first: what was handed over before the switch). ``callback(item, now=None)``
        serves both kinds (a DDS message converted with ``kind``)."""
        have = subs.get(key)
        if (have and have[0]) == want:
            return
        if want == 'polled':
            subs[key] = (want, self._hub.polled(self, topic, qos, callback, **polled))
        elif want == 'dds':
            subs[key] = (want, topics.subscribe_dds(self, kind, topic, qos, callback,
                                                    lambda header, exc: self._bad(topic, exc)))
        else:
            del subs[key]
        if have is not None:
            if have[0] == 'polled':
                self._hub.unsubscribe(self, have[1])
                have[1].drain()
            else:
                self.destroy_subscription(have[1])

    # -- callbacks: keep the latest, nothing more --------------------------------------------
    def _keep(self, store, key, value) -> None:
        if value is None:
            return
        with self._lock:
            _remember(store, key, value)

    def _bad(self, topic: str, exc: Exception) -> None:
        self.get_logger().warning(f'{topic}: cannot show: {exc}', throttle_duration_sec=5.0)

    def _on_marker(self, cam, marker: topics.MarkerCorners) -> None:
        self._keep(self.markers[cam], stamp_to_ns(marker.header.stamp),
                   [] if marker.corners is None else marker.corners)

    def _keep_image(self, cam, frame: topics.Frame) -> None:
        with self._lock:
            self.images[cam] = frame

    def _keep_camera_pose(self, cam, msg) -> None:
        pose = _pose_or_none(msg)
        if pose is not None:
            with self._lock:
                self.camera_poses[cam] = pose

    def _on_info(self, cam, msg, now=None) -> None:
        """``now``: when the camera handed it over (polled), else its arrival."""
        with self._lock:
            stamp = stamp_to_ns(msg.header.stamp)
            now = time.monotonic() if now is None else now
            self.status.on_frame(cam, stamp, now)
            _remember(self.frame_wall, stamp, max(self.frame_wall.get(stamp, 0.0), now))
            if cam not in self.infos:
                self.infos[cam] = msg

    def _on_pose(self, estimate: topics.Estimate, now=None) -> None:
        """``now``: when the estimator handed it over (polled: the worker drains it, and
        the set's leg lengths wake it), else its arrival (a DDS message wakes the worker)."""
        stamp, pose = stamp_to_ns(estimate.header.stamp), estimate.pose
        self._last_pose_wall = time.monotonic()
        with self._lock:
            _remember(self.poses, stamp, pose)
            self._latest_pose_stamp = stamp
        if now is None:
            self._wake.set()

    def _on_legs(self, legs: topics.LegLengths, now=None) -> None:
        """``now``: when the IK handed them over (polled: their notify woke the worker, which
        is draining them now), else their arrival (a DDS message wakes the worker)."""
        woken_already = now is not None
        now = time.monotonic() if now is None else now
        stamp = stamp_to_ns(legs.header.stamp)
        with self._lock:
            _remember(self.legs, stamp, np.array(legs.position, dtype=float))
            # Latency: the last camera of the set published (its camera_info) -> leg lengths.
            frame = self.frame_wall.get(stamp)
            if len(self._legs_pending) < _RECENT:
                self._legs_pending.append((stamp, None if frame is None else now - frame))
        if not woken_already:
            self._wake.set()

    def _on_truth_legs(self, msg) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            _remember(self.truth_legs, stamp, np.array(msg.position, dtype=float))

    # -- the worker: builds and sends, off the callback threads ------------------------------
    def camera_models(self) -> dict:
        """Cameras with intrinsics from camera_info and the pose from camera_pose; the nominal
        rig's model until camera_info arrives."""
        with self._lock:
            infos, poses = dict(self.infos), dict(self.camera_poses)
        key = (tuple(infos), tuple((c, tuple(p.position), tuple(p.quaternion))
                                   for c, p in poses.items()))
        if key == self._models_key:
            return self._models
        out = {}
        nominal = None
        for cam in self.cameras:
            if cam in infos:
                out[cam] = camera_from_info(infos[cam], cam, poses.get(cam))
            else:
                nominal = nominal or nominal_cameras(self.platform, 640, 480)
                out[cam] = nominal[cam].with_pose(poses[cam]) if cam in poses else nominal[cam]
        self._models_key, self._models = key, out
        return out

    def _run(self) -> None:
        next_scene = 0.0
        sent_stamp = None
        while not self._stop.is_set():
            # Woken by each set's leg lengths, which the loop has just finished with: the
            # view works in the gap before the next set, after a short pause that lets the
            # leg lengths' subscribers in this process run first. Polls every 50 ms all the
            # same (the images still show while no set completes). Cleared only when it
            # woke the worker: a wake that lands as a poll times out stays set for the next
            # pass, never swallowed (a full run once saw a set wake nothing).
            if self._wake.wait(timeout=0.05):
                self._wake.clear()
                self._stop.wait(AFTER_SET_S)
            now = time.monotonic()
            try:
                self._poll()
                self._send_series()
                with self._lock:
                    stamp = self._latest_pose_stamp
                if stamp is not None and stamp != sent_stamp and now >= next_scene:
                    next_scene = now + 1.0 / self.p['scene_rate_hz']
                    sent_stamp = stamp
                    self.publish_scene(stamp)
                if self.fox is not None:
                    self._send_next_image(now)
            except Exception as exc:  # noqa: BLE001 - the view must never stop the node
                self.get_logger().error(f'viewer update failed: {exc!r}',
                                        throttle_duration_sec=5.0)

    def publish_scene(self, stamp_ns: int) -> None:
        with self._lock:
            pose = self.poses.get(stamp_ns)
            truth = self.truth_poses.get(stamp_ns)
            legs = self.legs.get(stamp_ns)
        if pose is None:
            return
        # Built and sent only for whoever looks: RViz / a ROS tool, a Foxglove client.
        rviz = self.marker_pub.get_subscription_count() > 0
        plate_tf = self.plate_tf_pub.get_subscription_count() > 0
        camera_tfs = [c for c, pub in self.camera_tf_pubs.items()
                      if pub.get_subscription_count() > 0]
        fox_tf = self.fox is not None and self.fox['tf'].has_sinks()
        fox = self.fox is not None and self.fox['scene'].has_sinks()
        if not (rviz or plate_tf or camera_tfs or fox_tf or fox or self.tf_pub is not None):
            return
        cameras = self.camera_models()
        frame_poses = frames(pose, cameras)
        stamp = ns_to_stamp(stamp_ns)
        entities = self.scene.entities(pose, cameras, legs, truth) if rviz or fox else []
        if rviz:
            self.marker_pub.publish(marker_array(entities, stamp))
        if plate_tf:
            self.plate_tf_pub.publish(transform_msg('plate', pose, stamp))
        for cam in camera_tfs:
            key = f'{cam}_optical_frame'
            if key in frame_poses:
                self.camera_tf_pubs[cam].publish(transform_msg(key, frame_poses[key], stamp))
        if self.tf_pub is not None:
            self._publish_tf(frame_poses, stamp)
        if fox_tf or fox:
            from stewart_vision.viz.foxglove_scene import frame_transforms, scene_update
            if fox_tf:
                self.fox['tf'].log(frame_transforms(frame_poses, stamp_ns), log_time=stamp_ns)
            if fox:
                self.fox['scene'].log(scene_update(entities, stamp_ns), log_time=stamp_ns)
        self.scenes_sent += bool(entities)

    def _publish_tf(self, frame_poses, stamp) -> None:
        self.tf_pub.publish(TFMessage(transforms=[transform_msg('plate', frame_poses['plate'],
                                                                stamp)]))
        static = {k: v for k, v in frame_poses.items() if k != 'plate'}
        key = tuple((k, tuple(v.position), tuple(v.quaternion)) for k, v in static.items())
        if static and key != self._static_sent:
            self._static_sent = key
            self.tf_static_pub.publish(TFMessage(transforms=[
                transform_msg(k, v, stamp) for k, v in static.items()]))

    def _send_series(self) -> None:
        with self._lock:
            pending, self._legs_pending = self._legs_pending, []
            rows = [(s, lat, self.legs.get(s), self.truth_legs.get(s)) for s, lat in pending]
            now = time.monotonic()
            fps = {c: self.status.fps(c, now) for c in self.cameras}
        if self.fox is None:
            return
        want_legs, want_latency = (self.fox[k].has_sinks() for k in ('legs', 'latency'))
        lo, hi = self.platform.stroke_m
        for stamp, latency_s, legs, truth in rows:
            if legs is None:
                continue
            if want_legs:
                self.fox['legs'].log({
                    'stamp': stamp * 1e-9, 'extension_mm': [float(v) * 1e3 for v in legs],
                    'stroke_use': [float((v - lo) / (hi - lo)) for v in legs],
                    'error_mm': None if truth is None else [float(v) * 1e3
                                                            for v in legs - truth]},
                    log_time=stamp)
            if want_latency:
                self.fox['latency'].log({
                    'stamp': stamp * 1e-9, 'fps': fps,
                    'latency_ms': None if latency_s is None else latency_s * 1e3},
                    log_time=stamp)

    def _send_next_image(self, now: float) -> None:
        """The newest image of the camera whose turn it is (ImageTurns: one camera at a
        time, each at most image_rate_hz, spread evenly over time)."""
        from stewart_vision.viz.foxglove_scene import compressed_image
        with self._lock:
            # only cameras still subscribed: a drain racing an unsubscribe may leave one
            ready = {c for c in self.images if c in self._image_subs}
            cam = self._image_turns.take(now, ready)
            if cam is None:
                return
            frame = self.images.pop(cam)
            stamp = stamp_to_ns(frame.header.stamp)
            corners = self.markers[cam].get(stamp)
        image = overlay_image(frame.image, corners, self.p['image_max_width'])
        self.fox['images'][cam].log(
            compressed_image(image, stamp, frame.header.frame_id, self.p['jpeg_quality']),
            log_time=stamp)
        self.images_sent += 1

    def destroy_node(self):
        self._stop.set()
        self._wake.set()
        self._worker.join(timeout=2.0)
        if self.server is not None:
            self.server.stop()
            self.server = None
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(ViewerNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
