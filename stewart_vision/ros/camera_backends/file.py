"""Backend ``file``: a folder of images (sorted by name) or a video file
(stewart_vision.camera.sources.FileSource) read at ``rate_hz``, stamped at the timer."""

from __future__ import annotations

from stewart_vision.camera.sources import CameraSourceError, FileSource
from stewart_vision.ros.camera_backends.timed import TimedBackend, camera_of
from stewart_vision.ros.node_specs import Param

SPECS = (
    Param('file.path', '', 'A folder of images (sorted by name) or a video file'),
    Param('file.loop', True, 'Start again at the end'),
)


class FileBackend(TimedBackend):
    def __init__(self, node):
        camera = camera_of(node, 'file')
        try:
            source = FileSource(node.p['file.path'], node.p['file.loop'], camera=camera)
        except CameraSourceError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        super().__init__(node, source)
