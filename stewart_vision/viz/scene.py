"""The platform's 3-D scene as plain data: entities made of primitives, in ``base_link``.

One scene feeds both viewers: :mod:`stewart_vision.viz.foxglove_scene` encodes it as a Foxglove
SceneUpdate and the ROS viewer as a visualization_msgs/MarkerArray. Lengths are in metres, poses
are in the base frame (REP 103: origin at the centre of the lower joints' plane, z up), colours
are linear RGBA in [0, 1].

Entities: ``base`` (base disc and the six lower joints), ``plate`` (the plate disc at the
estimated pose, its upper joints and markers), ``ground_truth`` (the same plate as a ghost,
when known), ``leg_1`` .. ``leg_6`` (a line from lower to upper joint and its number, coloured
by stroke use), ``<camera>`` (a frustum and its name), ``axes`` (the base frame's x, y, z) and
``labels`` (A, B, C at the upper joints).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stewart_vision.camera.model import CameraModel
from stewart_vision.geometry.kinematics import upper_joints_base
from stewart_vision.geometry.platform import LEG_NAMES, UPPER_JOINT_NAMES, Platform
from stewart_vision.geometry.pose import Pose

# Stroke-use colour map: retracted (0) blue, mid-stroke green, extended (1) red; outside the
# stroke (or unknown) magenta.
_STROKE_STOPS = np.array([[0.15, 0.35, 1.0], [0.1, 0.8, 0.2], [1.0, 0.15, 0.1]])
OUT_OF_STROKE_RGBA = (1.0, 0.0, 1.0, 1.0)
PLATE_THICKNESS_M = 0.006
FRUSTUM_DEPTH_M = 0.06
LINE_WIDTH_M = 0.004
TEXT_SIZE_M = 0.02
GHOST_ALPHA = 0.3


@dataclass(frozen=True)
class Primitive:
    """One drawable: ``kind`` is cube, cylinder, sphere, lines (pairs of points: a line list),
    arrow or text. ``pose`` places it in the entity's frame (base_link); ``size`` is its extent
    (m: cube/cylinder/sphere diameters, arrow length and shaft diameter, text height);
    ``points`` (N, 3) are the line list's ends in base_link."""

    kind: str
    pose: Pose
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    text: str = ''


@dataclass(frozen=True)
class Entity:
    id: str
    primitives: tuple[Primitive, ...]
    frame_id: str = 'base_link'


def stroke_use(platform: Platform, extensions_m) -> np.ndarray:
    """(6,) fraction of its stroke each leg uses: 0 fully retracted, 1 fully extended; outside
    [0, 1] when the leg is outside its stroke, NaN when unknown."""
    lo, hi = platform.stroke_m
    return (np.asarray(extensions_m, dtype=float).reshape(6) - lo) / (hi - lo)


def stroke_colour(fraction: float) -> tuple[float, float, float, float]:
    """RGBA of a leg that uses ``fraction`` of its stroke (blue -> green -> red over [0, 1],
    magenta outside it or when unknown)."""
    if not np.isfinite(fraction) or fraction < 0.0 or fraction > 1.0:
        return OUT_OF_STROKE_RGBA
    s = fraction * 2.0
    i = min(int(s), 1)
    rgb = _STROKE_STOPS[i] + (s - i) * (_STROKE_STOPS[i + 1] - _STROKE_STOPS[i])
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _at(position, rotation=None) -> Pose:
    if rotation is None:
        return Pose(position)
    return Pose.from_matrix(rotation, np.asarray(position, dtype=float))


def _quaternion_product(a, b) -> tuple[float, float, float, float]:
    """a * b for quaternions (x, y, z, w): rotate by b, then by a."""
    ax, ay, az, aw = (float(v) for v in a)
    bx, by, bz, bw = (float(v) for v in b)
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def camera_frustum_points(camera: CameraModel, depth_m: float = FRUSTUM_DEPTH_M) -> np.ndarray:
    """(16, 3) line-list ends (base_link) of the camera's view pyramid, cut at ``depth_m``
    along the optical axis: four edges from the centre and the image rectangle."""
    w, h = camera.width, camera.height
    px = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    rays = np.linalg.solve(camera.k, np.column_stack([px, np.ones(4)]).T).T * depth_m
    corners = camera.pose.transform(rays)
    centre = camera.pose.position
    pts = []
    for i in range(4):
        pts += [centre, corners[i], corners[i], corners[(i + 1) % 4]]
    return np.array(pts)


def camera_entity(name: str, camera: CameraModel) -> Entity:
    colour = (1.0, 0.8, 0.2, 1.0)
    return Entity(name, (
        Primitive('lines', Pose([0, 0, 0]), (LINE_WIDTH_M / 2, 0, 0), colour,
                  camera_frustum_points(camera)),
        Primitive('text', Pose(camera.pose.position + [0, 0, 0.02]), (TEXT_SIZE_M, 0, 0),
                  colour, text=name)))


class SceneBuilder:
    """Builds the scene of one moment for one platform; what does not move (base, axes, the
    markers' place on the plate, each camera while its model stays the same) is computed once.
    """

    def __init__(self, platform: Platform):
        self.platform = platform
        x_to_y = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
        x_to_z = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]])
        self._axes = Entity('axes', tuple(
            Primitive('arrow', _at([0, 0, 0], rot), (0.08, 0.004, 0.0), rgba)
            for rot, rgba in ((np.eye(3), (1.0, 0.1, 0.1, 1.0)), (x_to_y, (0.1, 0.8, 0.1, 1.0)),
                              (x_to_z, (0.1, 0.3, 1.0, 1.0)))))
        r = float(np.linalg.norm(platform.lower_joints_base[0, :2])) + 0.03
        base = [Primitive('cylinder', Pose([0, 0, -0.005]), (2 * r, 2 * r, 0.01),
                          (0.35, 0.35, 0.4, 1.0))]
        base += [Primitive('sphere', Pose(p), (0.016,) * 3, (0.2, 0.2, 0.2, 1.0))
                 for p in platform.lower_joints_base]
        self._base = Entity('base', tuple(base))
        h = platform.marker_height_m
        self._marker_centres = platform.marker_centres_plate() - [0, 0, h / 2]
        self._marker_quaternions = [Pose.from_matrix(r, [0, 0, 0]).quaternion
                                    for r in platform.marker_rotations_plate()]
        self._cameras: dict[str, tuple] = {}

    def _plate(self, pose: Pose, alpha: float) -> list[Primitive]:
        p = self.platform
        d = 2 * p.plate_radius_m
        # The disc first, centred on the plate frame's origin: its pose is the plate's pose.
        prims = [Primitive('cylinder', pose, (d, d, PLATE_THICKNESS_M),
                           (*p.plate_rgb, 0.8 * alpha))]
        prims += [Primitive('sphere', Pose(j), (0.016,) * 3, (0.2, 0.2, 0.2, alpha))
                  for j in pose.transform(p.upper_joints_plate)]
        size = (p.marker_side_m, p.marker_side_m, p.marker_height_m)
        for centre, q in zip(pose.transform(self._marker_centres), self._marker_quaternions):
            prims.append(Primitive('cube', Pose(centre, _quaternion_product(pose.quaternion, q)),
                                   size, (*p.marker_rgb, alpha)))
        return prims

    def _camera(self, name: str, camera: CameraModel) -> Entity:
        key = (camera.width, camera.height, tuple(camera.k.ravel()),
               tuple(camera.pose.position), tuple(camera.pose.quaternion))
        cached = self._cameras.get(name)
        if cached is None or cached[0] != key:
            cached = self._cameras[name] = (key, camera_entity(name, camera))
        return cached[1]

    def entities(self, pose: Pose | None, cameras: dict[str, CameraModel] | None = None,
                 extensions_m=None, truth: Pose | None = None) -> list[Entity]:
        """The scene of one moment.

        Args:
            pose: the estimated plate pose (T_base_plate); None: no plate and no legs.
            cameras: camera models with poses (T_base_optical); those without are skipped.
            extensions_m: the six published leg extensions (m) that colour the legs; None:
                the legs are coloured by the IK of ``pose``.
            truth: the simulator's plate pose, drawn as a ghost.
        """
        platform = self.platform
        entities = [self._axes, self._base]
        if pose is not None:
            entities.append(Entity('plate', tuple(self._plate(pose, 1.0))))
            upper = upper_joints_base(platform, pose.position[None], pose.rotation[None])[0]
            if extensions_m is None:
                extensions_m = np.linalg.norm(upper - platform.lower_joints_base, axis=1) - \
                    platform.leg_offsets_m
            use = stroke_use(platform, extensions_m)
            for i, name in enumerate(LEG_NAMES):
                lo, up = platform.lower_joints_base[i], upper[i]
                rgba = stroke_colour(use[i])
                label = f'{i + 1}' + ('' if not np.isfinite(use[i]) else f' {use[i]:.0%}')
                entities.append(Entity(name, (
                    Primitive('lines', Pose([0, 0, 0]), (LINE_WIDTH_M, 0, 0), rgba,
                              np.array([lo, up])),
                    Primitive('text', Pose(lo + 0.3 * (up - lo) + [0, 0, 0.01]),
                              (TEXT_SIZE_M, 0, 0), rgba, text=label))))
            entities.append(Entity('labels', tuple(
                Primitive('text', Pose(p + [0, 0, 0.03]), (TEXT_SIZE_M, 0, 0), (1, 1, 1, 1),
                          text=n)
                for n, p in zip(UPPER_JOINT_NAMES, pose.transform(platform.upper_joints_plate)))))
        if truth is not None:
            entities.append(Entity('ground_truth', tuple(self._plate(truth, GHOST_ALPHA))))
        for name, camera in (cameras or {}).items():
            if camera.pose is not None:
                entities.append(self._camera(name, camera))
        return entities


def platform_scene(platform: Platform, pose: Pose | None,
                   cameras: dict[str, CameraModel] | None = None,
                   extensions_m=None, truth: Pose | None = None) -> list[Entity]:
    """The scene of one moment (see :meth:`SceneBuilder.entities`); a viewer that draws many
    moments keeps one SceneBuilder instead."""
    return SceneBuilder(platform).entities(pose, cameras, extensions_m, truth)


def frames(platform_pose: Pose | None, cameras: dict[str, CameraModel] | None = None
           ) -> dict[str, Pose]:
    """The frames the view publishes, child frame -> T_base_child: ``plate`` (the estimated
    pose) and ``<camera>_optical_frame`` (each camera with a pose), all parents base_link."""
    out = {} if platform_pose is None else {'plate': platform_pose}
    for name, camera in (cameras or {}).items():
        if camera.pose is not None:
            out[f'{name}_optical_frame'] = camera.pose
    return out
