"""Backend ``v4l2``: a real camera (stewart_vision.camera.sources.V4l2Source) read at
``rate_hz``, each frame stamped with its driver capture time on the node clock."""

from __future__ import annotations

from stewart_vision.camera.sources import CameraSourceError, V4l2Source
from stewart_vision.ros.camera_backends.timed import TimedBackend, camera_of
from stewart_vision.ros.parameter_spec import Param

SPECS = (
    Param('v4l2.device', '/dev/video0', 'Capture device'),
)


class V4l2Backend(TimedBackend):
    def __init__(self, node):
        camera = camera_of(node, 'v4l2')
        try:
            source = V4l2Source(node.p['v4l2.device'], camera.width, camera.height,
                                node.p['rate_hz'], lambda: node.get_clock().now().nanoseconds,
                                camera=camera)
        except CameraSourceError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        super().__init__(node, source)
