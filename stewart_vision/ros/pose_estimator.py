"""Pose-estimator node: the top plate's pose from the three cameras' markers.

Subscribes ``<camera>/marker`` (PolygonStamped), ``<camera>/camera_info`` and, unless
``extrinsics_file`` is set, ``<camera>/camera_pose`` (latched PoseStamped, T_base_optical).
Marker messages are synchronised by exact stamp; a set with a camera missing, late, or older
than ``max_age_s`` against this node's clock is not fused. Publishes ``pose``
(geometry_msgs/PoseStamped, plate in base_link, m) and ``pose_with_covariance``
(geometry_msgs/PoseWithCovarianceStamped), both with the images' stamp; what it cannot trust
(too few markers, large residual, outside the workspace, non-finite) goes to ``/diagnostics``
instead.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped, PoseWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from stewart_vision.camera.model import load_extrinsics
from stewart_vision.estimation.frame_sync import FrameSetSynchronizer
from stewart_vision.ros.conversions import (camera_from_info, marker_corners, msg_to_pose,
                                            pose_to_msg, stamp_to_ns)
from stewart_vision.ros.diagnostics import ERROR, OK, WARN, diagnostic, diagnostic_array
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import intra_process
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import LATCHED_QOS, RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.parameter_spec import Param
from stewart_vision.geometry.platform import load_platform
from stewart_vision.estimation.methods import METHODS, make_estimator
from stewart_vision.estimation.multiview import MultiviewConfig
from stewart_vision.estimation.types import measurement_from_corners
from stewart_vision.ros.shared_params import PLATFORM_FILE, cameras_param, check_camera_names

_MV = MultiviewConfig()
SPECS = (
    Param('method', 'multiview', 'multiview: calibrated reprojection fit of all twelve corners; '
          'paper: the paper\'s section 2.3.1', choices=tuple(METHODS)),
    cameras_param('Cameras looking at A, B, C'),
    PLATFORM_FILE,
    Param('max_age_s', 0.5, 'Marker sets older than this (node clock) are not fused',
          min_value=0.001, max_value=60.0, unit='s'),
    Param('extrinsics_file', '', 'Camera poses YAML (calibrate_extrinsics); empty: use the '
          '<camera>/camera_pose topics'),
    Param('paper_calibration_file', '', 'paper: gains and zero points YAML; empty: calibrate '
          'from the nominal rig'),
    Param('min_markers', _MV.min_markers, 'multiview: fewest markers a pose is fitted from',
          min_value=2, max_value=3),
    Param('max_rms_residual_px', _MV.max_rms_residual_px, 'multiview: reject fits whose RMS '
          'corner residual is larger', min_value=0.0, unit='px'),
    Param('corner_noise_px', _MV.corner_noise_px, 'multiview: expected corner noise (floor of '
          'the covariance scale)', min_value=1e-6, unit='px'),
    Param('base_frame', 'base_link', 'frame_id of the published pose'),
)
SUMMARY = 'pose_estimator: 6-DOF plate pose from the three markers (multiview or paper).'


class PoseEstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('pose_estimator', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.platform = load_platform(self.p['platform_file'] or None)
        self.cameras = check_camera_names(self.p['cameras'], self.platform, exact=True)
        self.fixed_poses = (load_extrinsics(self.p['extrinsics_file'])
                            if self.p['extrinsics_file'] else None)
        if self.fixed_poses is not None:
            missing = [c for c in self.cameras if c not in self.fixed_poses]
            if missing:
                raise ValueError(f'{self.p["extrinsics_file"]} has no pose for {missing}')
        self.infos, self.poses = {}, dict(self.fixed_poses or {})
        self.estimator, self._estimator_key, self.models = None, None, {}
        self.sync = FrameSetSynchronizer(self.cameras, int(self.p['max_age_s'] * 1e9))
        self.published = self.rejected = self.errors = 0
        self.last_reason = 'no marker set yet'
        self.pose_pub = intra_process.publisher(
            self, self.create_publisher(PoseStamped, 'pose', RESULT_QOS))
        self.cov_pub = self.create_publisher(PoseWithCovarianceStamped, 'pose_with_covariance',
                                             RESULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        for cam in self.cameras:
            intra_process.subscribe(self, self.create_subscription(
                PolygonStamped, f'{cam}/marker', lambda m, c=cam: self._on_marker(c, m),
                RESULT_QOS))
            self.create_subscription(CameraInfo, f'{cam}/camera_info',
                                     lambda m, c=cam: self.infos.__setitem__(c, m), SENSOR_QOS)
            if self.fixed_poses is None:
                self.create_subscription(
                    PoseStamped, f'{cam}/camera_pose',
                    lambda m, c=cam: self.poses.__setitem__(c, msg_to_pose(m.pose)),
                    LATCHED_QOS)
        self.create_timer(1.0, self._publish_diagnostics)

    def _ensure_estimator(self) -> bool:
        if any(c not in self.infos or c not in self.poses for c in self.cameras):
            return False
        key = tuple((tuple(self.infos[c].k), tuple(self.infos[c].d), tuple(self.poses[c].position),
                     tuple(self.poses[c].quaternion)) for c in self.cameras)
        if key != self._estimator_key:
            self.models = models = {c: camera_from_info(self.infos[c], c, self.poses[c])
                                    for c in self.cameras}
            if self.p['method'] == 'paper':
                options = {'paper_calibration_file': self.p['paper_calibration_file'] or None}
            else:
                options = {'min_markers': self.p['min_markers'],
                           'max_rms_residual_px': self.p['max_rms_residual_px'],
                           'corner_noise_px': self.p['corner_noise_px']}
            self.estimator = make_estimator(self.p['method'], self.platform, models, **options)
            self._estimator_key = key
        return True

    def _on_marker(self, cam: str, msg: PolygonStamped) -> None:
        try:
            pts = marker_corners(msg)     # None: not found
            now = self.get_clock().now().nanoseconds
            frame_set = self.sync.add(cam, stamp_to_ns(msg.header.stamp), pts, now)
            if frame_set is not None:
                self._fuse(frame_set, msg.header.stamp)
        except Exception as exc:  # noqa: BLE001 - one bad message must never wedge the node
            self.errors += 1
            self.last_reason = f'error: {exc!r}'
            self.get_logger().error(f'marker set failed: {exc!r}', throttle_duration_sec=5.0)

    def _fuse(self, frame_set, stamp) -> None:
        if not self._ensure_estimator():
            self.rejected += 1
            self.last_reason = 'waiting for camera_info and camera poses'
            return
        measurements = {c: measurement_from_corners(c, corners, self.models[c])
                        for c, corners in frame_set.items.items()}
        result = self.estimator.estimate(measurements)
        if not result.valid:
            self.rejected += 1
            self.last_reason = result.reason
            return
        self.published += 1
        self.last_reason = ''
        header = Header(stamp=stamp, frame_id=self.p['base_frame'])
        self.pose_pub.publish(intra_process.LocalPose(header, result.pose, result.legs,
                                                      self.platform))
        if self.cov_pub.get_subscription_count() > 0:
            cov = PoseWithCovarianceStamped()
            cov.header = header
            cov.pose.pose = pose_to_msg(result.pose)
            cov.pose.covariance = [float(v) for v in np.asarray(result.covariance).ravel()]
            self.cov_pub.publish(cov)

    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now().nanoseconds
        silent = self.sync.silent_cameras(now)
        if silent:
            level, text = ERROR, f'no markers from {silent}'
        elif self.last_reason:
            level, text = WARN, self.last_reason
        else:
            level, text = OK, 'publishing'
        s = self.sync.stats
        self.diag_pub.publish(diagnostic_array(self, [diagnostic(self, 'pose', level, text, {
            'method': self.p['method'], 'published': self.published, 'rejected': self.rejected,
            'errors': self.errors, 'sets_incomplete': s.incomplete_dropped, 'stale': s.stale,
            'late': s.late})]))


def main(args=None) -> int:
    return run_node(PoseEstimatorNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
