"""The view's Foxglove WebSocket server: one server on ``host:port`` (loopback by default)
with the view's channels, ``/scene``, ``/tf``, ``/<camera>/image``, ``/legs`` and
``/latency`` (stewart_vision.viz.foxglove_scene encodes what goes on them).
"""

from __future__ import annotations

import numpy as np

from stewart_vision.viz import foxglove_scene as fs

HOST = '127.0.0.1'


class FoxgloveServer:
    """Serves the channels; each ``watching_*`` says whether a client subscribes, each
    ``log_*`` sends (stamps in ns, used as log time). Raises ValueError, naming the address,
    when the server cannot start (a port taken)."""

    def __init__(self, cameras, port: int = 8765, host: str = HOST,
                 name: str = 'stewart_vision'):
        import foxglove
        from foxglove.channels import (CompressedImageChannel, FrameTransformsChannel,
                                       SceneUpdateChannel)
        # The channels close when their context is collected: the server object keeps it.
        self._context = ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=int(port),
                                                 context=ctx)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise ValueError(f'cannot serve Foxglove on {host}:{port}: {exc} (is another '
                             'viewer running? set foxglove_port)') from None
        self.host = host
        self._scene = SceneUpdateChannel(fs.SCENE_TOPIC, context=ctx)
        self._tf = FrameTransformsChannel(fs.TF_TOPIC, context=ctx)
        self._images = {c: CompressedImageChannel(fs.image_topic(c), context=ctx)
                        for c in cameras}
        self._legs = foxglove.Channel(fs.LEGS_TOPIC, context=ctx, schema=fs.LEGS_SCHEMA)
        self._latency = foxglove.Channel(fs.LATENCY_TOPIC, context=ctx,
                                         schema=fs.LATENCY_SCHEMA)

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f'ws://{self.host}:{self.port}'

    def watching_scene(self) -> bool:
        return self._scene.has_sinks()

    def watching_tf(self) -> bool:
        return self._tf.has_sinks()

    def watching_legs(self) -> bool:
        return self._legs.has_sinks()

    def watching_latency(self) -> bool:
        return self._latency.has_sinks()

    def watching_image(self, camera: str) -> bool:
        return self._images[camera].has_sinks()

    def log_scene(self, entities, stamp_ns: int) -> None:
        self._scene.log(fs.scene_update(entities, stamp_ns), log_time=stamp_ns)

    def log_tf(self, frame_poses: dict, stamp_ns: int) -> None:
        self._tf.log(fs.frame_transforms(frame_poses, stamp_ns), log_time=stamp_ns)

    def log_image(self, camera: str, image_rgb: np.ndarray, stamp_ns: int, frame_id: str,
                  quality: int) -> None:
        self._images[camera].log(fs.compressed_image(image_rgb, stamp_ns, frame_id, quality),
                                 log_time=stamp_ns)

    def log_legs(self, row: dict, stamp_ns: int) -> None:
        self._legs.log(row, log_time=stamp_ns)

    def log_latency(self, row: dict, stamp_ns: int) -> None:
        self._latency.log(row, log_time=stamp_ns)

    def stop(self) -> None:
        self._server.stop()
