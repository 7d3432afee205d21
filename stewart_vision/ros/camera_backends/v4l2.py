"""Backend ``v4l2``: a real camera (stewart_vision.camera.sources.V4l2Source) as a driver.

The pixel format and the camera controls (``v4l2.<control>``, the table
``stewart_vision.camera.v4l2_device.CONTROLS``) are set at open and read back into the camera's
diagnostics. A capture thread owns the device and keeps only its newest frame; each new frame
wakes the node's executor (intra_process.Hub.wake), which publishes it stamped with its driver
capture time, so no read ever blocks the executor and no stale frame is published. A device
that is lost (unplugged, stopped) is an ERROR on /diagnostics within a second and is reopened
with back-off (0.5 s doubling to 5 s), controls re-applied; the node never exits for it.

A device missing at start is still a one-line error (exit 2): a wrong ``v4l2.device`` should
not look like a camera that will come.
"""

from __future__ import annotations

from stewart_vision.camera.sources import CameraSourceError, V4l2Source
from stewart_vision.camera.v4l2_device import CONTROLS, PIXEL_FORMATS, SWITCH
from stewart_vision.detection.jpeg_fit import jpeg_quality
from stewart_vision.monitoring.status import ERROR, OK, WARN, Status
from stewart_vision.ros.camera_backends.timed import camera_of, publish_frame
from stewart_vision.ros import intra_process
from stewart_vision.ros.node_specs import Param


def _control_param(c) -> Param:
    if c.switch:
        return Param(f'v4l2.{c.name}', c.keep, c.description, choices=SWITCH)
    return Param(f'v4l2.{c.name}', c.keep, c.description, min_value=-1, unit=c.unit)


SPECS = (
    Param('v4l2.device', '/dev/video0', 'Capture device; best a stable name, '
          '/dev/v4l/by-path/... (docs/real-cameras.md)'),
    Param('v4l2.pixel_format', 'auto', 'Pixel format asked of the device (auto: the device\'s '
          'own); read back into the diagnostics. mjpeg: the JPEG is kept (Frame.jpeg)',
          choices=tuple(PIXEL_FORMATS)),
) + tuple(_control_param(c) for c in CONTROLS)


class V4l2Backend:
    def __init__(self, node):
        self.node = node
        camera = camera_of(node, 'v4l2')
        controls = {c.name: node.p[f'v4l2.{c.name}'] for c in CONTROLS}
        try:
            source = V4l2Source(node.p['v4l2.device'], camera.width, camera.height,
                                node.p['rate_hz'], lambda: node.get_clock().now().nanoseconds,
                                camera=camera, pixel_format=node.p['v4l2.pixel_format'],
                                controls=controls)
        except CameraSourceError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        self.source, self.camera = source, source.camera_info()
        report = source.report
        log = node.get_logger()
        log.info(f'{node.name}: {source.device} {report.pixel_format} {report.width}x'
                 f'{report.height} at {report.fps:g} Hz')
        for warning in report.warnings:
            log.warn(f'{node.name}: {warning}')
        self.jpeg_quality = None          # the MJPEG stream's quality, from its first frame
        # (a guard condition of the node, or a task on an executor without guard conditions)
        self._wake = intra_process.hub(node.context).wake(node, self._on_frame)
        source.start(on_frame=self._wake.trigger,
                     log=lambda message: log.warn(f'{node.name}: {source.device}: {message}'))

    def _on_frame(self) -> None:
        """On the executor: publish the newest frame the capture thread has (if any)."""
        node = self.node
        frame = self.source.next_frame()
        if frame is None:
            return
        if frame.jpeg is not None and self.jpeg_quality is None:
            self.jpeg_quality = jpeg_quality(frame.jpeg) or 0
            if self.jpeg_quality:
                node.get_logger().info(
                    f'{node.name}: MJPEG at JPEG quality {self.jpeg_quality} (its DQT table); '
                    f'set marker_detector\'s detector.jpeg_quality: {self.jpeg_quality} for '
                    'the compression-aware corner fit')
        publish_frame(node, self.camera, frame)

    def status(self, now: float) -> Status:
        """The device: ERROR while it is lost or silent, WARN for a control or format that did
        not take and while auto exposure / autofocus is on; its read-back values."""
        health = self.source.health()
        report = self.source.report
        values = {'device': self.source.device, **report.values(), **health.values}
        if self.jpeg_quality:
            values['jpeg_quality'] = self.jpeg_quality
        if health.error:
            return Status(ERROR, f'{self.source.device}: {health.error}', values)
        if report.warnings:
            return Status(WARN, '; '.join(report.warnings), values)
        return Status(OK, f'{report.pixel_format} {report.width}x{report.height}', values)

    def close(self) -> None:
        self.source.close()
