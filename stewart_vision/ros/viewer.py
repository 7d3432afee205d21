"""Viewer node: the platform for people to look at, in Foxglove and in RViz.

Subscribes ``pose``, ``leg_lengths``, ``ground_truth/pose`` and ``ground_truth/leg_lengths``
(when a simulator publishes them), and per camera ``camera_info``, ``camera_pose``,
``marker`` and, only while a Foxglove client watches that camera, ``image_raw``. Pose,
markers, camera_info, leg lengths and images are taken as polled in-process hand-overs where
their publishers share the process, through DDS otherwise (stewart_vision.ros.view_feed,
checked every 0.25 s; while polled, a second publisher of the topic in another process does
not reach the view).

Publishes, stamped with the pose's stamp, at most ``scene_rate_hz``:
``platform_markers`` (visualization_msgs/MarkerArray: the scene of stewart_vision.viz.scene,
while subscribed),
``transforms/plate`` (geometry_msgs/TransformStamped base_link -> plate) and
``transforms/<camera>`` (base_link -> <camera>_optical_frame), both while subscribed; where
tf2_msgs is installed also
``/tf`` (the plate) and ``/tf_static`` (the cameras), while either is subscribed.

With ``foxglove`` (the default) it serves a Foxglove WebSocket on 127.0.0.1:``foxglove_port``
(never another interface; stewart_vision.viz.foxglove_server): ``/scene``, ``/tf``,
``/<camera>/image`` (JPEG with the detector's corners drawn, at most ``image_rate_hz``, scaled
down to ``image_max_width``; the cameras take turns, one encoding at a time, spread evenly
over time), and the plottable JSON series ``/legs`` (extension_mm, stroke_use, error_mm
against ground truth) and ``/latency`` (latency_ms, fps per camera).

Diagnostics (``/diagnostics``, every 0.25 s): ``viewer: view`` WARN while no new pose arrives.

The callbacks only keep the latest values; a worker thread (stewart_vision.viz.worker), woken
by each set's leg lengths and polling every 50 ms, drains the polled inputs and builds and
sends everything, so a slow client or a busy view drops updates and never delays the
pipeline (docs/design/viewer-threading.md).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.clock import Clock, ClockType
from visualization_msgs.msg import MarkerArray

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.geometry.platform import load_platform
from stewart_vision.monitoring.live_status import LiveStatus
from stewart_vision.ros.conversions import camera_from_info, ns_to_stamp, stamp_to_ns
from stewart_vision.monitoring.status import OK, WARN, Status
from stewart_vision.ros import topics
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param, cameras_param, check_camera_names
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.scene_msgs import TFMessage, TfSender, marker_array, transform_msg
from stewart_vision.ros.view_feed import Feed
from stewart_vision.viz.foxglove_scene import latency_row, legs_row
from stewart_vision.viz.foxglove_server import FoxgloveServer
from stewart_vision.viz.image_turns import ImageTurns
from stewart_vision.viz.overlay import overlay_image
from stewart_vision.viz.scene import SceneBuilder, frames
from stewart_vision.viz.worker import Worker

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
AFTER_SET_S = 0.002   # the worker's pause after a set's leg lengths (their subscribers first)
POLL_S = 0.05         # the worker's pass without a wake (images show while no set completes)


def _remember(store: OrderedDict, key, value) -> None:
    store[key] = value
    while len(store) > _RECENT:
        store.popitem(last=False)


class ViewerNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('viewer', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.cameras = check_camera_names(self.p['cameras'], self.platform)
        self._lock = threading.Lock()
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
        self._latest_pose_stamp = self._sent_stamp = None
        self._next_scene = 0.0
        self._last_pose_wall = None
        self.scenes_sent = self.images_sent = 0
        self.marker_pub = self.create_publisher(MarkerArray, 'platform_markers', RESULT_QOS)
        self.plate_tf_pub = self.create_publisher(TransformStamped, 'transforms/plate',
                                                  RESULT_QOS)
        self.camera_tf_pubs = {c: self.create_publisher(TransformStamped, f'transforms/{c}',
                                                        RESULT_QOS) for c in self.cameras}
        self.tf = None
        if TFMessage is not None:
            self.tf = TfSender(self.create_publisher(TFMessage, '/tf', 10),
                               self.create_publisher(TFMessage, '/tf_static', LATCHED_QOS))
        # A pose that is no pose (topics.pose_problem) is not shown: a throttled warning.
        topics.subscribe_dds(self, topics.ESTIMATE, 'ground_truth/pose', RESULT_QOS,
                             lambda e: self._keep(self.truth_poses, stamp_to_ns(e.header.stamp),
                                                  e.pose), self._on_error('ground_truth/pose'))
        topics.subscribe_dds(self, topics.LEGS, 'ground_truth/leg_lengths', RESULT_QOS,
                             self._on_truth_legs, self._on_error('ground_truth/leg_lengths'))
        for cam in self.cameras:
            topics.subscribe_dds(self, topics.ESTIMATE, f'{cam}/camera_pose', LATCHED_QOS,
                                 lambda e, c=cam: self._keep_camera_pose(c, e),
                                 self._on_error(f'{cam}/camera_pose'))
        self.server = None
        if self.p['foxglove']:
            self.server = FoxgloveServer(self.cameras, int(self.p['foxglove_port']))
            self.get_logger().info(f'Foxglove: open {self.server.url} in the Foxglove app '
                                   '(Open connection -> Foxglove WebSocket)')
        self.worker = Worker(self._pass, self._pass_failed, poll_s=POLL_S,
                             after_wake_s=AFTER_SET_S)
        # Polled in-process or through DDS, drained in this order: per camera marker and
        # camera_info, then the set's pose and leg lengths (whose hand-over wakes the
        # worker), then the images a client watches (the newest one only).
        self.feed = Feed(self, self._bad_input)
        for cam in self.cameras:
            self.feed.add(f'{cam}/marker', topics.MARKER, f'{cam}/marker', RESULT_QOS,
                          lambda m, now, c=cam: self._on_marker(c, m))
            self.feed.add(f'{cam}/camera_info', topics.CAMERA_INFO, f'{cam}/camera_info',
                          SENSOR_QOS, lambda m, now, c=cam: self._on_info(c, m, now))
        self.feed.add('pose', topics.ESTIMATE, 'pose', RESULT_QOS, self._on_pose)
        self.feed.add('leg_lengths', topics.LEGS, 'leg_lengths', RESULT_QOS, self._on_legs,
                      notify=self.worker.wake)
        for cam in self.cameras:
            self.feed.add(('image', cam), topics.FRAME, f'{cam}/image_raw', SENSOR_QOS,
                          lambda f, now, c=cam: self._keep_image(c, f),
                          wanted=lambda c=cam: self.server is not None
                          and self.server.watching_image(c), depth=1)
        # Steady clock: the checks run while sim time stands still too.
        self.create_timer(0.25, self._update_feed, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diagnostics = Updater(self)
        self.diagnostics.add('view', self._view_status)
        self.worker.start()

    @property
    def foxglove_port(self) -> int | None:
        return None if self.server is None else self.server.port

    def _view_status(self, now_s: float) -> Status:
        """OK while poses arrive; WARN when the view has had nothing new for a second (the
        estimator's own diagnostics say why)."""
        values = {'scenes_sent': self.scenes_sent, 'images_sent': self.images_sent,
                  'foxglove': '' if self.server is None else self.server.url}
        last = self._last_pose_wall
        if last is None:
            return Status(WARN, 'no pose to show yet', values)
        if now_s - last > 1.0:
            return Status(WARN, f'no new pose for {now_s - last:.1f} s', values)
        return Status(OK, 'showing the estimated pose', values)

    def _update_feed(self) -> None:
        self.feed.update()
        with self._lock:        # images of a camera no client watches any more go
            for cam in [c for c in self.images if self.feed.mode(('image', c)) is None]:
                del self.images[cam]

    def _bad_input(self, topic: str, exc: Exception) -> None:
        self.get_logger().warning(f'{topic}: cannot show: {exc}', throttle_duration_sec=5.0)

    def _on_error(self, topic: str):
        return lambda header, exc: self._bad_input(topic, exc)

    # -- callbacks: keep the latest, nothing more (``now``: the hand-over time when polled,
    # -- None for a DDS message) ------------------------------------------------------------
    def _keep(self, store, key, value) -> None:
        if value is None:
            return
        with self._lock:
            _remember(store, key, value)

    def _on_marker(self, cam, marker: topics.MarkerCorners) -> None:
        self._keep(self.markers[cam], stamp_to_ns(marker.header.stamp),
                   [] if marker.corners is None else marker.corners)

    def _keep_image(self, cam, frame: topics.Frame) -> None:
        with self._lock:
            self.images[cam] = frame

    def _keep_camera_pose(self, cam, estimate: topics.Estimate) -> None:
        with self._lock:
            self.camera_poses[cam] = estimate.pose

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
        """Polled, the set's leg lengths wake the worker; a DDS pose wakes it itself."""
        stamp = stamp_to_ns(estimate.header.stamp)
        self._last_pose_wall = time.monotonic()
        with self._lock:
            _remember(self.poses, stamp, estimate.pose)
            self._latest_pose_stamp = stamp
        if now is None:
            self.worker.wake()

    def _on_legs(self, legs: topics.LegLengths, now=None) -> None:
        """Polled, their hand-over woke the worker (which drains them now); DDS leg lengths
        wake it."""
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
            self.worker.wake()

    def _on_truth_legs(self, legs: topics.LegLengths) -> None:
        stamp = stamp_to_ns(legs.header.stamp)
        with self._lock:
            _remember(self.truth_legs, stamp, np.array(legs.position, dtype=float))

    # -- the worker's pass: builds and sends, off the callback threads -----------------------
    def _pass(self, now: float) -> None:
        self.feed.poll()
        self._send_series()
        with self._lock:
            stamp = self._latest_pose_stamp
        if stamp is not None and stamp != self._sent_stamp and now >= self._next_scene:
            self._next_scene = now + 1.0 / self.p['scene_rate_hz']
            self._sent_stamp = stamp
            self.publish_scene(stamp)
        if self.server is not None:
            self._send_next_image(now)

    def _pass_failed(self, exc: Exception) -> None:
        self.get_logger().error(f'viewer update failed: {exc!r}', throttle_duration_sec=5.0)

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
        fox_tf = self.server is not None and self.server.watching_tf()
        fox = self.server is not None and self.server.watching_scene()
        tf = self.tf is not None and self.tf.watched()
        if not (rviz or plate_tf or camera_tfs or fox_tf or fox or tf):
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
        if tf:
            self.tf.send(frame_poses, stamp)
        if fox_tf:
            self.server.log_tf(frame_poses, stamp_ns)
        if fox:
            self.server.log_scene(entities, stamp_ns)
        self.scenes_sent += bool(entities)

    def _send_series(self) -> None:
        with self._lock:
            pending, self._legs_pending = self._legs_pending, []
            rows = [(s, lat, self.legs.get(s), self.truth_legs.get(s)) for s, lat in pending]
            now = time.monotonic()
            fps = {c: self.status.fps(c, now) for c in self.cameras}
        if self.server is None:
            return
        want_legs, want_latency = self.server.watching_legs(), self.server.watching_latency()
        for stamp, latency_s, legs, truth in rows:
            if legs is None:
                continue
            if want_legs:
                self.server.log_legs(legs_row(stamp, legs, truth, self.platform.stroke_m),
                                     stamp)
            if want_latency:
                self.server.log_latency(latency_row(stamp, latency_s, fps), stamp)

    def _send_next_image(self, now: float) -> None:
        """The newest image of the camera whose turn it is (ImageTurns: one camera at a
        time, each at most image_rate_hz, spread evenly over time)."""
        with self._lock:
            # only cameras still subscribed: a drain racing an unsubscribe may leave one
            ready = {c for c in self.images if self.feed.mode(('image', c)) is not None}
            cam = self._image_turns.take(now, ready)
            if cam is None:
                return
            frame = self.images.pop(cam)
            stamp = stamp_to_ns(frame.header.stamp)
            corners = self.markers[cam].get(stamp)
        image = overlay_image(frame.image, corners, self.p['image_max_width'])
        self.server.log_image(cam, image, stamp, frame.header.frame_id, self.p['jpeg_quality'])
        self.images_sent += 1

    def destroy_node(self):
        self.worker.stop()
        self.feed.close()
        if self.server is not None:
            self.server.stop()
            self.server = None
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(ViewerNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
