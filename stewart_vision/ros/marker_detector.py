"""Marker-detector node: finds each camera's square marker (coarse-to-fine, sub-pixel).

Subscribes ``<camera>/image_raw`` and ``<camera>/camera_info`` for each camera; publishes per
camera ``<camera>/marker`` (geometry_msgs/PolygonStamped: the four sub-pixel corners in pixels,
clockwise on screen starting at the top-left one; empty when not found),
``<camera>/marker_centroid`` (geometry_msgs/PointStamped: x, y = area centroid in px,
z = area in px^2; NaN when not found) and, only while someone subscribes,
``<camera>/marker_overlay`` (sensor_msgs/Image). Headers are the source image's header.
Diagnostics on ``/diagnostics`` once a second: found / not found, detection time, frames
dropped. Image subscriptions keep only the latest frame, so a slow detector drops frames
instead of queueing them.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from stewart_vision.detection.detector import (DetectorConfig, MarkerTracker, detect_marker,
                                               draw_overlay, warm_up)
from stewart_vision.ros.conversions import (camera_from_info, image_to_msg, msg_to_image,
                                            stamp_to_ns)
from stewart_vision.ros.diagnostics import ERROR, OK, WARN, diagnostic, diagnostic_array
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import intra_process
from stewart_vision.ros.params import declare_parameters, on_dynamic_update
from stewart_vision.ros.qos import RESULT_QOS, image_qos
from stewart_vision.ros.parameter_spec import Param
from stewart_vision.ros.shared_params import cameras_param, check_camera_names

_D = DetectorConfig()
SPECS = (
    cameras_param('Cameras to detect in'),
    Param('qos', 'sensor_data', 'QoS of the image subscriptions',
          choices=('sensor_data', 'reliable', 'system_default')),
    Param('use_distortion', True, 'Fit the square\'s edges on undistorted points using the '
          'camera_info distortion'),
    Param('tracking', True, 'Search where the marker was in the last frame first'),
    Param('detector.scale_factor', _D.scale_factor, 'Coarse scan step (the paper\'s scale '
          'factor)', min_value=1, max_value=200, read_only=False, unit='px'),
    Param('detector.score_threshold', _D.score_threshold, 'Marker colour score threshold',
          min_value=0.0, max_value=255.0, read_only=False, unit='grey levels'),
    Param('detector.colour_weights', tuple(_D.colour_weights), 'Colour score = w . (r, g, b)',
          read_only=False),
    Param('detector.min_area_px', _D.min_area_px, 'Smallest marker area accepted',
          min_value=1.0, read_only=False, unit='px^2'),
    Param('detector.roi_margin_px', _D.roi_margin_px, 'Margin around the measured marker of its '
          'ROI (the overlay; plus scale_factor: the region searched first in the next frame)',
          min_value=0, max_value=500, read_only=False, unit='px'),
)
SUMMARY = 'marker_detector: sub-pixel square marker detection for the three cameras.'
NAN = float('nan')


class _CameraState:
    def __init__(self, config):
        self.tracker = MarkerTracker(config)
        self.lens = None
        self.found = 0
        self.missed = 0
        self.status = 'no image yet'
        self.detect_ms = NAN
        self.last_stamp_ns = None
        self.period_ns = None
        self.dropped = 0
        self.errors = 0


class MarkerDetectorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('marker_detector', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.cameras = check_camera_names(self.p['cameras'])
        self.config = self._config_from(self.p)
        self.config.validate()
        warm_up()         # compile the edge kernels before the first frame arrives
        self.add_on_set_parameters_callback(on_dynamic_update(SPECS, self._apply))
        self.state = {}
        qos = image_qos(self.p['qos'])
        self.marker_pub, self.centroid_pub, self.overlay_pub = {}, {}, {}
        for cam in self.cameras:
            self.state[cam] = _CameraState(self.config)
            self.marker_pub[cam] = intra_process.publisher(self, self.create_publisher(
                PolygonStamped, f'{cam}/marker', RESULT_QOS))
            self.centroid_pub[cam] = self.create_publisher(
                PointStamped, f'{cam}/marker_centroid', RESULT_QOS)
            self.overlay_pub[cam] = self.create_publisher(Image, f'{cam}/marker_overlay', qos)
            intra_process.subscribe(self, self.create_subscription(
                Image, f'{cam}/image_raw', lambda m, c=cam: self._on_image(c, m), qos))
            self.create_subscription(CameraInfo, f'{cam}/camera_info',
                                     lambda m, c=cam: self._on_info(c, m), qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)

    @staticmethod
    def _config_from(p: dict) -> DetectorConfig:
        return DetectorConfig(
            scale_factor=int(p['detector.scale_factor']),
            colour_weights=tuple(float(v) for v in p['detector.colour_weights']),
            score_threshold=float(p['detector.score_threshold']),
            min_area_px=float(p['detector.min_area_px']),
            roi_margin_px=int(p['detector.roi_margin_px']))

    def _apply(self, changes: dict) -> None:
        self.p.update(changes)
        config = self._config_from(self.p)
        config.validate()
        self.config = config
        for st in self.state.values():
            st.tracker = MarkerTracker(config)

    def _on_info(self, cam: str, msg: CameraInfo) -> None:
        st = self.state[cam]
        if self.p['use_distortion'] and any(msg.d):
            if st.lens is None or list(st.lens.d) != list(msg.d)[:5]:
                st.lens = camera_from_info(msg, cam)

    def _on_image(self, cam: str, msg: Image) -> None:
        st = self.state[cam]
        stamp = stamp_to_ns(msg.header.stamp)
        if st.last_stamp_ns is not None:
            dt = stamp - st.last_stamp_ns
            if dt > 0:
                st.period_ns = dt if st.period_ns is None else min(st.period_ns, dt)
                st.dropped += max(0, round(dt / st.period_ns) - 1)
        st.last_stamp_ns = stamp
        try:
            image = msg_to_image(msg)
            t0 = time.perf_counter()
            det = (st.tracker.detect(image, lens=st.lens) if self.p['tracking']
                   else detect_marker(image, self.config, lens=st.lens))
            st.detect_ms = (time.perf_counter() - t0) * 1e3
        except ValueError as exc:
            st.errors += 1
            st.status = f'bad image: {exc}'
            self._publish_result(cam, msg.header, None)
            return
        if det.found:
            st.found += 1
            st.status = 'found'
        else:
            st.missed += 1
            st.status = f'{det.status.name.lower()}: {det.message}'
        self._publish_result(cam, msg.header, det if det.found else None)
        if self.overlay_pub[cam].get_subscription_count() > 0:
            self.overlay_pub[cam].publish(image_to_msg(draw_overlay(image, det), msg.header))

    def _publish_result(self, cam: str, header, det) -> None:
        point = PointStamped()
        point.header = header
        if det is None:
            point.point.x = point.point.y = point.point.z = NAN
        else:
            point.point.x, point.point.y = float(det.centroid[0]), float(det.centroid[1])
            point.point.z = float(det.area)
        self.marker_pub[cam].publish(intra_process.LocalMarker(
            header, None if det is None else det.corners))
        self.centroid_pub[cam].publish(point)

    def _publish_diagnostics(self) -> None:
        statuses = []
        for cam, st in self.state.items():
            level = OK if st.status == 'found' else (ERROR if st.errors else WARN)
            statuses.append(diagnostic(self, cam, level, st.status, {
                'found': st.found, 'not_found': st.missed, 'frames_dropped': st.dropped,
                'detection_ms': 'nan' if math.isnan(st.detect_ms) else f'{st.detect_ms:.3f}',
                'tracking': self.p['tracking'], 'bad_images': st.errors}))
        self.diag_pub.publish(diagnostic_array(self, statuses))


def main(args=None) -> int:
    return run_node(MarkerDetectorNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
