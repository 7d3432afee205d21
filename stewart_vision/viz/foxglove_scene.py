"""The scene and the frames as Foxglove messages (foxglove-sdk's protobuf schemas).

``scene_update`` turns :func:`stewart_vision.viz.scene.platform_scene` entities into one
``foxglove.SceneUpdate``; ``frame_transforms`` the frames into ``foxglove.FrameTransforms``;
``compressed_image`` an RGB image into a JPEG ``foxglove.CompressedImage``; ``legs_row`` and
``latency_row`` are the plottable JSON series (schemas ``LEGS_SCHEMA``, ``LATENCY_SCHEMA``).
Stamps are in ns.
"""

from __future__ import annotations

import cv2
import numpy as np
from foxglove.messages import (ArrowPrimitive, Color, CompressedImage, CubePrimitive,
                               CylinderPrimitive, FrameTransform, FrameTransforms,
                               LinePrimitive, LinePrimitiveLineType, Point3, Pose as FgPose,
                               Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
                               TextPrimitive, Timestamp, Vector3)

from stewart_vision.geometry.pose import Pose
from stewart_vision.viz.scene import Entity, Primitive

# The viewer's Foxglove channels (the layout file names the same ones).
SCENE_TOPIC, TF_TOPIC, LEGS_TOPIC, LATENCY_TOPIC = '/scene', '/tf', '/legs', '/latency'


_NUMBER = {'type': 'number'}
_SIX = {'type': 'array', 'items': _NUMBER, 'minItems': 6, 'maxItems': 6}
LEGS_SCHEMA = {'type': 'object', 'properties': {
    'stamp': _NUMBER, 'extension_mm': _SIX, 'stroke_use': _SIX,
    'error_mm': {'type': ['array', 'null'], 'items': _NUMBER}}}
LATENCY_SCHEMA = {'type': 'object', 'properties': {
    'stamp': _NUMBER, 'latency_ms': {'type': ['number', 'null']}, 'fps': {'type': 'object'}}}


def image_topic(camera: str) -> str:
    return f'/{camera}/image'


def timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(sec=int(stamp_ns // 1_000_000_000), nsec=int(stamp_ns % 1_000_000_000))


def fg_pose(pose: Pose) -> FgPose:
    p, q = pose.position, pose.quaternion
    return FgPose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                  orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                         w=float(q[3])))


def _colour(rgba) -> Color:
    return Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _size(s) -> Vector3:
    return Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2]))


def scene_entity(entity: Entity, stamp_ns: int) -> SceneEntity:
    kinds = {'cube': [], 'cylinder': [], 'sphere': [], 'lines': [], 'arrow': [], 'text': []}
    for prim in entity.primitives:
        kinds[prim.kind].append(_primitive(prim))
    return SceneEntity(timestamp=timestamp(stamp_ns), frame_id=entity.frame_id, id=entity.id,
                       cubes=kinds['cube'], cylinders=kinds['cylinder'],
                       spheres=kinds['sphere'], lines=kinds['lines'], arrows=kinds['arrow'],
                       texts=kinds['text'])


def _primitive(prim: Primitive):
    pose, colour = fg_pose(prim.pose), _colour(prim.rgba)
    if prim.kind == 'cube':
        return CubePrimitive(pose=pose, size=_size(prim.size), color=colour)
    if prim.kind == 'cylinder':
        return CylinderPrimitive(pose=pose, size=_size(prim.size), bottom_scale=1.0,
                                 top_scale=1.0, color=colour)
    if prim.kind == 'sphere':
        return SpherePrimitive(pose=pose, size=_size(prim.size), color=colour)
    if prim.kind == 'lines':
        return LinePrimitive(type=LinePrimitiveLineType.LineList, pose=pose,
                             thickness=float(prim.size[0]), scale_invariant=False,
                             points=[Point3(x=float(x), y=float(y), z=float(z))
                                     for x, y, z in prim.points], color=colour)
    if prim.kind == 'arrow':
        length, diameter = float(prim.size[0]), float(prim.size[1])
        return ArrowPrimitive(pose=pose, shaft_length=0.8 * length, shaft_diameter=diameter,
                              head_length=0.2 * length, head_diameter=2.5 * diameter,
                              color=colour)
    if prim.kind == 'text':
        return TextPrimitive(pose=pose, billboard=True, font_size=float(prim.size[0]),
                             scale_invariant=False, color=colour, text=prim.text)
    raise ValueError(f'unknown primitive kind {prim.kind!r}')


def scene_update(entities: list[Entity], stamp_ns: int) -> SceneUpdate:
    """All entities, replacing those of the same id the client shows."""
    return SceneUpdate(entities=[scene_entity(e, stamp_ns) for e in entities])


def frame_transforms(frames: dict[str, Pose], stamp_ns: int,
                     parent: str = 'base_link') -> FrameTransforms:
    out = []
    for child, pose in frames.items():
        p, q = pose.position, pose.quaternion
        out.append(FrameTransform(
            timestamp=timestamp(stamp_ns), parent_frame_id=parent, child_frame_id=child,
            translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))
    return FrameTransforms(transforms=out)


def compressed_image(image_rgb: np.ndarray, stamp_ns: int, frame_id: str,
                     quality: int = 80) -> CompressedImage:
    """A JPEG of an RGB uint8 image."""
    ok, data = cv2.imencode('.jpg', cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f'cannot encode a {image_rgb.shape} image as JPEG')
    return CompressedImage(timestamp=timestamp(stamp_ns), frame_id=frame_id,
                           data=data.tobytes(), format='jpeg')


def legs_row(stamp_ns: int, legs_m, truth_m, stroke_m) -> dict:
    """``/legs``: the six extensions (mm), the fraction of the stroke ``(lo, hi)`` (m) each
    uses, and their error against ground truth (mm; None without it)."""
    lo, hi = stroke_m
    legs = np.asarray(legs_m, dtype=float)
    return {'stamp': stamp_ns * 1e-9, 'extension_mm': [float(v) * 1e3 for v in legs],
            'stroke_use': [float((v - lo) / (hi - lo)) for v in legs],
            'error_mm': None if truth_m is None else [
                float(v) * 1e3 for v in legs - np.asarray(truth_m, dtype=float)]}


def latency_row(stamp_ns: int, latency_s: float | None, fps: dict) -> dict:
    """``/latency``: a set's latency (ms; None when not timed) and each camera's frame rate."""
    return {'stamp': stamp_ns * 1e-9, 'fps': fps,
            'latency_ms': None if latency_s is None else latency_s * 1e3}
