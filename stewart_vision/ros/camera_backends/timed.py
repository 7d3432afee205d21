"""What the ``file`` and ``v4l2`` backends share: the camera model from ``camera_info_url`` /
``camera_info_file`` (one of them required) and ``extrinsics_file``; and the timer of
``file``, at ``rate_hz``, that publishes the source's next frame (stamped with its capture
time, else the timer's; a frame with ``jpeg`` bytes, a device's own JPEG, goes onto
image_raw/compressed unchanged). ``v4l2`` is woken by its capture thread instead
(camera_backends/v4l2.py)."""

from __future__ import annotations

from stewart_vision.camera.sources import CameraSourceError, check_camera_matches, with_extrinsics
from stewart_vision.ros.conversions import ns_to_stamp


def camera_of(node, backend: str):
    camera, _ = node.calibration()
    if camera is None:
        raise ValueError(f'backend {backend} needs a calibration: camera_info_url, '
                         f'{node.calibration_url.path} or camera_info_file (a '
                         'camera_calibration_parsers YAML; see calibrate_intrinsics)')
    return with_extrinsics(camera, node.p['extrinsics_file'])


def publish_frame(node, camera, frame) -> None:
    """Publish a source's frame through the node: its size checked against ``camera``'s
    camera_info, stamped with its capture time (else the node's now), a device's own JPEG
    (``frame.jpeg``) passed on to image_raw/compressed unchanged."""
    try:
        check_camera_matches(camera, frame.image)
    except CameraSourceError as exc:
        node.get_logger().error(str(exc), throttle_duration_sec=5.0)
        return
    stamp = frame.stamp_ns
    node.publish(frame.image, ns_to_stamp(stamp) if stamp else node.get_clock().now().to_msg(),
                 jpeg=getattr(frame, 'jpeg', None))


class TimedBackend:
    """Publishes ``self.source.next_frame()`` at ``rate_hz``; a subclass opens the source."""

    def __init__(self, node, source):
        self.node, self.source = node, source
        self.camera = source.camera_info()
        node.create_timer(1.0 / node.p['rate_hz'], self._on_timer)

    def _on_timer(self) -> None:
        node = self.node
        try:
            frame = self.source.next_frame()
        except CameraSourceError as exc:
            node.get_logger().error(str(exc), throttle_duration_sec=5.0)
            return
        if frame is not None:
            publish_frame(node, node.camera, frame)

    def close(self) -> None:
        self.source.close()
