"""Pose-estimator node: the top plate's pose from the three cameras' markers.

Subscribes ``<camera>/marker`` (PolygonStamped), ``<camera>/camera_info`` and, unless
``extrinsics_file`` is set, ``<camera>/camera_pose`` (latched PoseStamped, T_base_optical).
Marker messages of free-running (or triggered) cameras are grouped into frame sets by
:class:`~stewart_vision.estimation.frame_sync.FrameSetSynchronizer`: each camera's newest
marker, each used once, all within ``sync_window_s`` of each other and none older than
``max_age_s`` against this node's clock; the time policy there refuses zero, future and
backward stamps and resets on a clock jump back. A set is fused at its reference time, the
newest stamp of the set, with the plate's motion between the stamps compensated
(:mod:`~stewart_vision.estimation.motion`, ``skew_compensation``: a joint fit of the pose and
the plate's motion to the corners of the recent sets at their own stamps).

Publishes ``pose`` (geometry_msgs/PoseStamped, plate in base_link, m),
``pose_with_covariance`` (geometry_msgs/PoseWithCovarianceStamped) and ``twist``
(geometry_msgs/TwistStamped, the plate's linear (m/s) and angular (rad/s) velocity in
base_link axes, from the motion fit once its window holds three sets), all stamped with the
set's reference time;
what it cannot trust (too few markers, large residual, outside the workspace, non-finite, a
set that cannot be formed) goes to ``/diagnostics`` instead.
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.camera.model import camera_info_problem, load_extrinsics
from stewart_vision.estimation.frame_sync import SyncConfig
from stewart_vision.estimation.motion import (AUTO_WEIGHTS_LACK_OF_FIT, SHORT_WINDOW_LACK_OF_FIT,
                                              SHORT_WINDOW_SETS, STAMP_ROWS, WEIGHTINGS,
                                              MotionConfig, RowTiming, SkewCompensatedFusion,
                                              check_rolling_shutter)
from stewart_vision.estimation.motion import READOUT_RANGE
from stewart_vision.monitoring.status import FrequencyStatus, Status, TimestampStatus
from stewart_vision.ros.conversions import (camera_from_info, msg_to_pose,
                                            ns_to_stamp, pose_to_msg, stamp_to_ns)
from stewart_vision.ros.diagnostics import ERROR, OK, WARN, Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.params import declare_parameters, on_dynamic_update
from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.node_specs import PLATFORM_FILE, Param, cameras_param, check_camera_names
from stewart_vision.geometry.platform import load_platform
from stewart_vision.estimation.methods import METHODS, make_estimator
from stewart_vision.estimation import multiview_kernels
from stewart_vision.estimation.multiview import MultiviewConfig
from stewart_vision.estimation.types import measurement_from_corners

SPECS = (
    Param('method', 'multiview', 'multiview: calibrated reprojection fit of all twelve corners; '
          'paper: the paper\'s section 2.3.1', choices=tuple(METHODS)),
    cameras_param('Cameras looking at A, B, C'),
    PLATFORM_FILE,
    Param.of(SyncConfig, 'max_age_s'),
    Param.of(SyncConfig, 'sync_window_s'),
    Param.of(SyncConfig, 'future_tolerance_s'),
    Param('skew_compensation', True, 'Fuse each set at its newest stamp with the plate\'s '
          'motion between the cameras\' stamps removed (joint fit of pose, velocity, '
          'acceleration and jerk to the corners of the last motion_window_sets sets at their '
          'stamps)'),
    Param.of(MotionConfig, 'window_sets', name='motion_window_sets'),
    Param.of(MotionConfig, 'horizon_s', name='velocity_window_s'),
    Param.of(MotionConfig, 'weight_span_s', name='motion_weight_span_s'),
    Param('motion_weighting', MotionConfig.weighting, 'When the joint fit weighs its images '
          'by age (motion_weight_span_s): auto while the window\'s sets show the cubic\'s '
          f'truncation (their mean lack of fit above {AUTO_WEIGHTS_LACK_OF_FIT:g}; above '
          f'{SHORT_WINDOW_LACK_OF_FIT:g} it also fits only the newest {SHORT_WINDOW_SETS} '
          'sets), always (the whole window), never',
          choices=WEIGHTINGS),
    Param('readout_s', (0.0, 0.0, 0.0), 'Rolling shutter: per camera (cameras order) the '
          'time from the first row\'s exposure to the last row\'s; 0: a global shutter. Each '
          'corner is fitted at its own row\'s instant', range=READOUT_RANGE, read_only=False,
          unit='s'),
    Param('stamp_row', 'first', 'The row whose exposure instant the image stamp marks: '
          'first (V4L2 UVC drivers stamp the start of the frame\'s exposure), middle or last',
          choices=tuple(STAMP_ROWS), read_only=False),
    Param('extrinsics_file', '', 'Camera poses YAML (calibrate_extrinsics); empty: use the '
          '<camera>/camera_pose topics'),
    Param('paper_calibration_file', '', 'paper: gains and zero points YAML; empty: calibrate '
          'from the nominal rig'),
    Param.of(MultiviewConfig, 'min_markers'),
    Param.of(MultiviewConfig, 'max_rms_residual_px'),
    Param.of(MultiviewConfig, 'corner_noise_px'),
    Param('base_frame', 'base_link', 'frame_id of the published pose'),
)
SUMMARY = 'pose_estimator: 6-DOF plate pose from the three markers (multiview or paper).'


class PoseEstimatorNode(BaseNode):
    def __init__(self, **kwargs):
        super().__init__('pose_estimator', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.cameras = check_camera_names(self.p['cameras'], self.platform, exact=True)
        check_rolling_shutter(self.cameras, self.p['readout_s'], self.p['stamp_row'])
        self.add_on_set_parameters_callback(on_dynamic_update(
            SPECS, self.p, lambda candidate: None, lambda candidate: check_rolling_shutter(
                self.cameras, candidate['readout_s'], candidate['stamp_row'])))
        self.fixed_poses = (load_extrinsics(self.p['extrinsics_file'])
                            if self.p['extrinsics_file'] else None)
        if self.fixed_poses is not None:
            missing = [c for c in self.cameras if c not in self.fixed_poses]
            if missing:
                raise ValueError(f'{self.p["extrinsics_file"]} has no pose for {missing}')
        self.infos, self.poses = {}, dict(self.fixed_poses or {})
        self._info_keys: dict = {}      # camera: (width, height, K, D) of infos[camera]
        self.estimator, self._estimator_key, self.models = None, None, {}
        self._sources = None        # the infos and poses behind _estimator_key
        self.sync = SyncConfig(self.p['max_age_s'], self.p['sync_window_s'],
                               self.p['future_tolerance_s']).synchronizer(self.cameras)
        self.fusion = None
        self._rows, self._rows_key = {}, None
        if self.p['method'] == 'multiview':
            # Compile now, not inside the first set's callback (one line first when cold).
            multiview_kernels.warm_up(log=self.get_logger().warning)
        self.published = self.rejected = self.errors = 0
        self.compensated = 0
        self.last_reason = 'no marker set yet'
        self._stamp_problem: tuple[float, str] | None = None   # (monotonic s, text)
        self._reset_event: tuple[float, str] | None = None
        self._last_set_s = -float('inf')
        self.info_refused = 0
        self._info_problem: tuple[float, str] | None = None
        self.pose_pub = topics.publisher(self, topics.ESTIMATE, 'pose', RESULT_QOS)
        self.cov_pub = self.create_publisher(PoseWithCovarianceStamped, 'pose_with_covariance',
                                             RESULT_QOS)
        self.twist_pub = self.create_publisher(TwistStamped, 'twist', RESULT_QOS)
        for cam in self.cameras:
            topics.subscribe(self, topics.MARKER, f'{cam}/marker', RESULT_QOS,
                             lambda m, c=cam: self._on_marker(c, m))
            topics.subscribe(self, topics.CAMERA_INFO, f'{cam}/camera_info', SENSOR_QOS,
                             lambda m, c=cam: self._on_info(c, m))
            if self.fixed_poses is None:
                self.create_subscription(
                    PoseStamped, f'{cam}/camera_pose',
                    lambda m, c=cam: self.poses.__setitem__(c, msg_to_pose(m.pose)),
                    LATCHED_QOS)
        self.pose_rate = FrequencyStatus(None)
        self.pose_stamps = TimestampStatus(self.p['future_tolerance_s'], self.p['max_age_s'])
        self.updater = Updater(self)
        self.updater.add('pose', self._pose_status)
        self.updater.add('sync', self._sync_status)

    def _on_info(self, cam: str, msg: CameraInfo) -> None:
        """A camera_info that camera_info_problem refuses (NaN, k1 = 1e6) is not used and is
        reported; the last good one stays, and a good one afterwards replaces it. One with the
        size, K and D of the camera_info in use changes nothing (a camera sends one per frame)
        and is not checked again."""
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d))
        if key == self._info_keys.get(cam):
            return
        problem = camera_info_problem(msg.width, msg.height, msg.k, msg.d)
        if problem is None:
            self.infos[cam] = msg
            self._info_keys[cam] = key
            return
        self.info_refused += 1
        self._info_problem = (time.monotonic(), f'camera_info of {cam} refused: {problem}')

    def _ensure_estimator(self) -> bool:
        """Build the estimator for the current camera_info and camera poses (again when one
        of them changed); False while one is missing. The messages the estimator was built
        from are kept: while the same objects are in place, nothing is compared."""
        if any(c not in self.infos or c not in self.poses for c in self.cameras):
            return False
        sources = tuple(self.infos[c] for c in self.cameras) + tuple(
            self.poses[c] for c in self.cameras)
        if self._sources is not None and all(a is b for a, b in zip(sources, self._sources)):
            return True
        key = tuple(self._info_keys[c] + (tuple(self.poses[c].position),
                                          tuple(self.poses[c].quaternion))
                    for c in self.cameras)
        if key != self._estimator_key:
            self.models = models = {c: camera_from_info(self.infos[c], c, self.poses[c])
                                    for c in self.cameras}
            if self.p['method'] == 'paper':
                options = {'paper_calibration_file': self.p['paper_calibration_file'] or None}
                if not options['paper_calibration_file']:
                    from stewart_vision.calibration.paper import nominal_paper_calibration
                    options['calibration'] = nominal_paper_calibration(self.platform, models)
            else:
                options = {'min_markers': self.p['min_markers'],
                           'max_rms_residual_px': self.p['max_rms_residual_px'],
                           'corner_noise_px': self.p['corner_noise_px']}
            self.estimator = make_estimator(self.p['method'], self.platform, models, **options)
            self.fusion = SkewCompensatedFusion(self.estimator, self.p['skew_compensation'],
                                                window_sets=self.p['motion_window_sets'],
                                                horizon_s=self.p['velocity_window_s'],
                                                weight_span_s=self.p['motion_weight_span_s'],
                                                weighting=self.p['motion_weighting'])
            self._estimator_key = key
        self._sources = sources
        return True

    def _on_marker(self, cam: str, marker: topics.MarkerCorners) -> None:
        try:
            now = self.get_clock().now().nanoseconds
            stats = self.sync.stats
            before = (stats.zero_stamps + stats.future_stamps + stats.backwards_stamps,
                      stats.clock_resets)
            frame_set = self.sync.add(cam, stamp_to_ns(marker.header.stamp),
                                      marker.corners, now)
            after = (stats.zero_stamps + stats.future_stamps + stats.backwards_stamps,
                     stats.clock_resets)
            if after[1] > before[1]:
                self._reset_event = (time.monotonic(), self.sync.last_problem)
                self.get_logger().warning(self.sync.last_problem)
                if self.fusion is not None:
                    self.fusion.reset()
                if after[0] == before[0]:
                    self.last_reason = self.sync.last_problem
            if after[0] > before[0]:
                self._stamp_problem = (time.monotonic(), self.sync.last_problem)
                self.get_logger().warning(self.sync.last_problem, throttle_duration_sec=5.0)
            if frame_set is not None:
                self._last_set_s = time.monotonic()
                self._fuse(frame_set)
        except Exception as exc:  # noqa: BLE001 - one bad message must never wedge the node
            self.errors += 1
            self.last_reason = f'error: {exc!r}'
            self.get_logger().error(f'marker set failed: {exc!r}', throttle_duration_sec=5.0)

    def _fuse(self, frame_set) -> None:
        if not self._ensure_estimator():
            self.rejected += 1
            self.last_reason = 'waiting for camera_info and camera poses'
            return
        measurements = {c: measurement_from_corners(c, corners, self.models[c])
                        for c, corners in frame_set.items.items()}
        result, twist = self.fusion.fuse(measurements, frame_set.stamps, frame_set.stamp_ns,
                                         self._row_timing())
        if not result.valid:
            self.rejected += 1
            self.last_reason = result.reason
            return
        self.published += 1
        self.compensated += int(self.fusion.compensated)
        self.last_reason = ''
        header = Header(stamp=ns_to_stamp(frame_set.stamp_ns), frame_id=self.p['base_frame'])
        # The twist goes out before the pose, so a subscriber of both (the IK, for the legs'
        # velocities) normally has a pose's twist when the pose arrives; in-process the pose
        # carries it.
        if twist is not None:
            tw = TwistStamped()
            tw.header = header
            (tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z) = (
                float(v) for v in twist.linear)
            (tw.twist.angular.x, tw.twist.angular.y, tw.twist.angular.z) = (
                float(v) for v in twist.angular)
            self.twist_pub.publish(tw)
        self.pose_pub.publish(topics.Estimate(header, result.pose, result.legs, self.platform,
                                              twist))
        if self.cov_pub.get_subscription_count() > 0:
            cov = PoseWithCovarianceStamped()
            cov.header = header
            cov.pose.pose = pose_to_msg(result.pose)
            cov.pose.covariance = [float(v) for v in np.asarray(result.covariance).ravel()]
            self.cov_pub.publish(cov)
        self.pose_rate.tick(time.monotonic())
        self.pose_stamps.tick(frame_set.stamp_ns * 1e-9, self.get_clock().now().nanoseconds * 1e-9)

    def _row_timing(self) -> dict:
        """The rolling-shutter cameras' RowTiming, rebuilt only when a readout, the stamp row
        or an image height changed."""
        key = (tuple(self.p['readout_s']), self.p['stamp_row'],
               tuple(self.infos[c].height for c in self.cameras))
        if key != self._rows_key:
            self._rows = RowTiming.per_camera(self.cameras, key[0], key[1],
                                              dict(zip(self.cameras, key[2])))
            self._rows_key = key
        return self._rows

    def _pose_status(self, now_s: float) -> Status:
        """The published pose stream (ERROR when nothing is published) and its stamps."""
        rate = self.pose_rate.status(now_s)
        stamps = self.pose_stamps.status(self.get_clock().now().nanoseconds * 1e-9)
        values = {**rate.values, **stamps.values, 'method': self.p['method'],
                  'published': self.published, 'rejected': self.rejected,
                  'compensated': self.compensated, 'errors': self.errors}
        if rate.level == ERROR:
            why = self.last_reason or self.sync.last_problem or self.sync.waiting
            return Status(ERROR, f'not publishing ({rate.message})' + (f': {why}' if why else ''),
                          values)
        if self.last_reason:
            return Status(WARN, f'publishing {rate.message}; last set rejected: '
                          f'{self.last_reason}', values)
        level = OK if stamps.level == OK or stamps.level == WARN else stamps.level
        return Status(level, f'publishing {rate.message}' if level == OK else stamps.message,
                      values)

    def _sync_status(self, now_s: float) -> Status:
        """Frame sets: why they cannot be formed, the skew, the time policy's refusals."""
        st, sync = self.sync.stats, self.sync
        now = self.get_clock().now().nanoseconds
        values = {'sets': st.emitted, 'window_s': f'{sync.window_ns * 1e-9:.4f}',
                  'skew_last_s': 'none' if st.last_skew_ns is None
                  else f'{st.last_skew_ns * 1e-9:.4f}',
                  'skew_max_s': f'{st.max_skew_ns * 1e-9:.4f}',
                  'out_of_window': st.out_of_window, 'superseded': st.superseded,
                  'stale': st.stale,
                  'zero_stamps': st.zero_stamps, 'future_stamps': st.future_stamps,
                  'backwards_stamps': st.backwards_stamps, 'clock_resets': st.clock_resets,
                  'skew_compensation': self.p['skew_compensation'],
                  'camera_info_refused': self.info_refused}
        for cam in self.cameras:
            period = sync.period_ns(cam)
            values[f'{cam}_period_s'] = 'unknown' if period is None else f'{period * 1e-9:.4f}'
        silent = sync.silent_cameras(now)
        if silent:
            return Status(ERROR, f'no markers from {silent}', values)
        if self._stamp_problem and now_s - self._stamp_problem[0] <= 1.0:
            return Status(ERROR, self._stamp_problem[1], values)
        if self._reset_event and now_s - self._reset_event[0] <= 1.0:
            return Status(WARN, self._reset_event[1], values)
        if self._info_problem and now_s - self._info_problem[0] <= 1.0:
            return Status(WARN, self._info_problem[1], values)
        if now_s - self._last_set_s > self.pose_rate.timeout_s:
            return Status(WARN, sync.last_problem or sync.waiting or 'no frame set', values)
        return Status(OK, 'frame sets ok', values)


def main(args=None) -> int:
    return run_node(PoseEstimatorNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
