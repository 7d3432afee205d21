"""Marker-detector node: finds each camera's square marker (coarse-to-fine, sub-pixel).

Subscribes ``<camera>/image_raw`` (with ``image_transport: compressed``,
``<camera>/image_raw/compressed``: sensor_msgs/CompressedImage, jpeg or png as
image_transport's compressed plugin publishes it, decoded with OpenCV at the subscription to
the same RGB array; one that does not decode is a bad image) and ``<camera>/camera_info`` for
each camera; publishes per
camera ``<camera>/marker`` (geometry_msgs/PolygonStamped: the four sub-pixel corners in pixels,
clockwise on screen starting at the top-left one; empty when not found),
``<camera>/marker_centroid`` (geometry_msgs/PointStamped: x, y = area centroid in px,
z = area in px^2; NaN when not found) and, only while someone subscribes,
``<camera>/marker_overlay`` (sensor_msgs/Image). Headers are the source image's header.
Diagnostics on ``/diagnostics`` four times a second, one status per camera: ERROR when no image
came for 0.5 s ("no images"), or a bad image in the last second; WARN "not found" (the marker
is not in the last image) or "camera_info refused" (a camera_info that fails
camera_info_problem is not used: the last good lens stays); OK "found", with the rates of
images in and markers found. Image subscriptions keep only the latest frame, so a slow
detector drops frames instead of queueing them.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import CameraInfo, Image

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.camera.model import camera_info_problem
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker, warm_up
from stewart_vision.detection.tracker import MarkerTracker
from stewart_vision.monitoring.stream_rate import DropCounter
from stewart_vision.ros.conversions import camera_from_info, image_to_msg, stamp_to_ns
from stewart_vision.monitoring.status import (ERROR, OK, WARN, FrequencyStatus, Status,
                                              worst)
from stewart_vision.ros.diagnostics import Updater
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.intra_process import readonly
from stewart_vision.ros.params import declare_parameters, on_dynamic_update
from stewart_vision.ros.qos import RESULT_QOS, image_qos
from stewart_vision.ros.node_specs import Param, cameras_param, check_camera_names
from stewart_vision.viz.overlay import draw_overlay

_D = DetectorConfig()
SPECS = (
    cameras_param('Cameras to detect in'),
    Param('qos', 'sensor_data', 'QoS of the image subscriptions',
          choices=('sensor_data', 'reliable', 'system_default')),
    Param('image_transport', 'raw', 'raw: subscribe <camera>/image_raw (sensor_msgs/Image); '
          'compressed: <camera>/image_raw/compressed (sensor_msgs/CompressedImage, jpeg or '
          'png, decoded with OpenCV)', choices=('raw', 'compressed')),
    Param('use_distortion', True, 'Fit the square\'s edges on undistorted points using the '
          'camera_info distortion'),
    Param('tracking', True, 'Search where the marker was in the last frame first'),
    Param.of(DetectorConfig, 'scale_factor', 'detector.scale_factor', read_only=False),
    Param.of(DetectorConfig, 'score_threshold', 'detector.score_threshold', read_only=False),
    Param('detector.colour_weights', tuple(_D.colour_weights), 'Colour score = w . (r, g, b)',
          read_only=False),
    Param('detector.edge_weights', tuple(_D.edge_weights), 'Edge signal = w . (r, g, b), '
          'larger inside the marker: its edges are fitted (default: minus the luma, for a '
          'marker darker than the plate)', read_only=False),
    Param.of(DetectorConfig, 'min_area_px', 'detector.min_area_px', read_only=False),
    Param.of(DetectorConfig, 'roi_margin_px', 'detector.roi_margin_px', read_only=False),
    Param.of(DetectorConfig, 'jpeg_quality', 'detector.jpeg_quality', read_only=False),
)
SUMMARY = 'marker_detector: sub-pixel square marker detection for the three cameras.'
NAN = float('nan')
# A bad image (or a refused camera_info) is reported for this long after it happened.
HOLD_S = 1.0


class _CameraState:
    def __init__(self, config):
        self.tracker = MarkerTracker(config)
        self.lens = None
        self.info_key = None          # the last camera_info applied (size, K, D)
        self.info_problem: tuple[float, str] | None = None   # (monotonic s, why) refused
        self.info_refused = 0
        self.images = FrequencyStatus(None)
        self.found_rate = FrequencyStatus(None)
        self.last_found = False
        self.last_error: tuple[float, str] | None = None    # (monotonic s, why) bad image
        self.found = 0
        self.missed = 0
        self.status = 'no image yet'
        self.detect_ms = NAN
        self.drops = DropCounter()     # against the stream's median period; reset on a pause
        self.errors = 0


def specs_with_jpeg_quality(quality: int) -> tuple:
    """SPECS with ``detector.jpeg_quality`` defaulting to ``quality`` (the cameras' own, where
    the pipeline knows it): a value the node is told, 0 included, still stands."""
    return tuple(dataclasses.replace(p, default=int(quality))
                 if p.name == 'detector.jpeg_quality' else p for p in SPECS)


class MarkerDetectorNode(BaseNode):
    def __init__(self, specs: tuple = SPECS, **kwargs):
        """``specs``: SPECS, or :func:`specs_with_jpeg_quality`'s."""
        super().__init__('marker_detector', namespace=kwargs.pop('namespace', '/stewart'),
                         **kwargs)
        self.p = declare_parameters(self, specs)
        self.cameras = check_camera_names(self.p['cameras'])
        self.config = self._config_from(self.p)
        self.config.validate()
        # Compile the edge kernels before the first frame arrives (says so first when the cache
        # is cold: `compile_kernels` after an install avoids it).
        warm_up(log=self.get_logger().warning)
        self.add_on_set_parameters_callback(on_dynamic_update(
            SPECS, self.p, self._apply, lambda p: self._config_from(p).validate()))
        self.state = {}
        qos = image_qos(self.p['qos'])
        self.marker_pub, self.centroid_pub, self.overlay_pub = {}, {}, {}
        for cam in self.cameras:
            self.state[cam] = _CameraState(self.config)
            self.marker_pub[cam] = topics.publisher(self, topics.MARKER, f'{cam}/marker',
                                                    RESULT_QOS)
            self.centroid_pub[cam] = self.create_publisher(
                PointStamped, f'{cam}/marker_centroid', RESULT_QOS)
            self.overlay_pub[cam] = self.create_publisher(Image, f'{cam}/marker_overlay', qos)
            # Either way the callback gets a Frame (decoded or converted at the subscription).
            on_image = (lambda f, c=cam: self._on_image(c, f))
            on_error = (lambda header, exc, c=cam: self._on_bad_image(c, header, exc))
            if self.p['image_transport'] == 'compressed':
                topics.subscribe_dds(self, topics.COMPRESSED_FRAME,
                                     f'{cam}/image_raw/compressed', qos, on_image, on_error)
            else:
                topics.subscribe(self, topics.FRAME, f'{cam}/image_raw', qos, on_image,
                                 on_error)
            topics.subscribe(self, topics.CAMERA_INFO, f'{cam}/camera_info', qos,
                             lambda m, c=cam: self._on_info(c, m))
        self.diagnostics = Updater(self)
        for cam in self.cameras:
            self.diagnostics.add(cam, lambda now, c=cam: self._camera_status(c, now))

    @staticmethod
    def _config_from(p: dict) -> DetectorConfig:
        return DetectorConfig(
            scale_factor=int(p['detector.scale_factor']),
            colour_weights=tuple(float(v) for v in p['detector.colour_weights']),
            edge_weights=tuple(float(v) for v in p['detector.edge_weights']),
            score_threshold=float(p['detector.score_threshold']),
            min_area_px=float(p['detector.min_area_px']),
            roi_margin_px=int(p['detector.roi_margin_px']),
            jpeg_quality=int(p['detector.jpeg_quality']))

    def _apply(self, candidate: dict) -> None:
        """Swap in a validated configuration (on_dynamic_update updates self.p after)."""
        config = self._config_from(candidate)
        trackers = {cam: MarkerTracker(config) for cam in self.state}
        self.config = config
        for cam, st in self.state.items():
            st.tracker = trackers[cam]

    def _on_info(self, cam: str, msg: CameraInfo) -> None:
        """Use the camera's lens (with use_distortion) once camera_info_problem accepts it; a
        refused one changes nothing (the last good lens stays) and is reported; a later good
        one (all-zero D included: no lens) replaces it."""
        st = self.state[cam]
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d))
        if key == st.info_key:
            return
        problem = camera_info_problem(msg.width, msg.height, msg.k, msg.d)
        if problem:
            st.info_refused += 1
            st.info_problem = (time.monotonic(), problem)
            self.get_logger().warning(f'{cam}: {problem}', throttle_duration_sec=5.0)
            return
        st.info_key = key
        st.lens = (camera_from_info(msg, cam) if self.p['use_distortion'] and any(msg.d)
                   else None)

    def _on_bad_image(self, cam: str, header, exc: Exception) -> None:
        """An image that did not convert (an encoding not read, a compressed image that does
        not decode): counted as an image, and a bad one."""
        st = self.state[cam]
        st.drops.add(stamp_to_ns(header.stamp))
        st.images.tick(time.monotonic())
        self._bad_image(cam, header, exc)

    def _bad_image(self, cam: str, header, exc: Exception) -> None:
        st = self.state[cam]
        st.errors += 1
        st.status = f'bad image: {exc}'
        st.last_error = (time.monotonic(), st.status)
        st.last_found = False
        self._publish_result(cam, header, None)

    def _on_image(self, cam: str, frame: topics.Frame) -> None:
        st = self.state[cam]
        st.drops.add(stamp_to_ns(frame.header.stamp))
        st.images.tick(time.monotonic())
        image = frame.image
        try:
            t0 = time.perf_counter()
            det = (st.tracker.detect(image, lens=st.lens) if self.p['tracking']
                   else detect_marker(image, self.config, lens=st.lens))
            st.detect_ms = (time.perf_counter() - t0) * 1e3
        except ValueError as exc:
            return self._bad_image(cam, frame.header, exc)
        st.last_found = det.found
        if det.found:
            st.found += 1
            st.found_rate.tick(time.monotonic())
            st.status = 'found'
        else:
            st.missed += 1
            st.status = f'{det.status.name.lower()}: {det.message}'
        self._publish_result(cam, frame.header, det if det.found else None)
        if self.overlay_pub[cam].get_subscription_count() > 0:
            self.overlay_pub[cam].publish(image_to_msg(draw_overlay(image, det), frame.header))

    def _publish_result(self, cam: str, header, det) -> None:
        self.marker_pub[cam].publish(topics.MarkerCorners(
            header, None if det is None else readonly(np.array(det.corners, dtype=float))))
        if self.centroid_pub[cam].get_subscription_count() == 0:
            return          # volatile: a sample no reader has matched reaches nobody
        point = PointStamped()
        point.header = header
        if det is None:
            point.point.x = point.point.y = point.point.z = NAN
        else:
            point.point.x, point.point.y = float(det.centroid[0]), float(det.centroid[1])
            point.point.z = float(det.area)
        self.centroid_pub[cam].publish(point)

    def _camera_status(self, cam: str, now: float) -> Status:
        """One camera's truth: no images is ERROR (a camera that died is never "found"), a bad
        image is ERROR while recent (then counted), not found is WARN."""
        st = self.state[cam]
        values = {'found': st.found, 'not_found': st.missed, 'frames_dropped': st.drops.dropped,
                  'bad_images': st.errors, 'camera_info_refused': st.info_refused,
                  'detection_ms': 'nan' if math.isnan(st.detect_ms) else f'{st.detect_ms:.3f}',
                  'tracking': self.p['tracking'],
                  'markers_found_hz': f'{st.found_rate.rate_hz(now):.2f}',
                  'lens': 'none' if st.lens is None else str(list(st.lens.d))}
        parts = []
        images = st.images.status(now)
        values.update({f'images_{k}': v for k, v in images.values.items()})
        if images.level != OK:
            parts.append(Status(images.level, images.message.replace('events', 'images')))
        if st.last_error and now - st.last_error[0] <= HOLD_S:
            parts.append(Status(ERROR, st.last_error[1]))
        elif st.images.total and not st.last_found and images.level == OK:
            parts.append(Status(WARN, st.status))
        if st.info_problem and now - st.info_problem[0] <= HOLD_S:
            parts.append(Status(WARN, f'camera_info refused: {st.info_problem[1]}'))
        if not parts:
            parts.append(Status(OK, 'found'))
        top = worst(parts)
        return Status(top.level, top.message, values)


def main(args=None) -> int:
    return run_node(MarkerDetectorNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
