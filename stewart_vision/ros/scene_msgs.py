"""The view's scene as ROS messages: RViz markers (visualization_msgs/MarkerArray) from the
entities of stewart_vision.viz.scene, and the frames as transforms (geometry_msgs/
TransformStamped; tf2_msgs/TFMessage on ``/tf`` and ``/tf_static`` where tf2_msgs is
installed)."""

from __future__ import annotations

from geometry_msgs.msg import Point, TransformStamped
from visualization_msgs.msg import Marker, MarkerArray

from stewart_vision.ros.conversions import pose_to_msg
from stewart_vision.viz.scene import Entity

try:                                   # not installable from the registries here
    from tf2_msgs.msg import TFMessage
except ImportError:                    # pragma: no cover - depends on the ROS install
    TFMessage = None

MARKER_TYPES = {'cube': Marker.CUBE, 'cylinder': Marker.CYLINDER, 'sphere': Marker.SPHERE,
                'lines': Marker.LINE_LIST, 'arrow': Marker.ARROW,
                'text': Marker.TEXT_VIEW_FACING}


def marker_array(entities: list[Entity], stamp) -> MarkerArray:
    """The scene as RViz markers: namespace = entity id, one marker per primitive, after a
    DELETEALL so that entities no longer in the scene disappear."""
    out = MarkerArray()
    out.markers.append(Marker(action=Marker.DELETEALL))
    for entity in entities:
        for index, prim in enumerate(entity.primitives):
            m = Marker()
            m.header.stamp, m.header.frame_id = stamp, entity.frame_id
            m.ns, m.id, m.type, m.action = entity.id, index, MARKER_TYPES[prim.kind], Marker.ADD
            m.pose = pose_to_msg(prim.pose)
            m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in prim.rgba)
            if prim.kind == 'lines':
                m.scale.x = float(prim.size[0])
                m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in prim.points]
            elif prim.kind == 'arrow':
                m.scale.x, m.scale.y, m.scale.z = (float(prim.size[0]), float(prim.size[1]),
                                                   2.5 * float(prim.size[1]))
            elif prim.kind == 'text':
                m.scale.z = float(prim.size[0])
                m.text = prim.text
            else:
                m.scale.x, m.scale.y, m.scale.z = (float(v) for v in prim.size)
            out.markers.append(m)
    return out


def transform_msg(child: str, pose, stamp, parent: str = 'base_link') -> TransformStamped:
    """``parent`` -> ``child`` at ``pose`` (the child's pose in the parent frame)."""
    t = TransformStamped()
    t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
        float(v) for v in pose.position)
    q = pose.quaternion
    (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
     t.transform.rotation.w) = (float(v) for v in q)
    return t


class TfSender:
    """The plate on ``/tf`` each time, the other frames (the cameras) on the latched
    ``/tf_static`` only when one of them changed; ``message(transforms=[...])`` builds what
    is published (default tf2_msgs/TFMessage)."""

    def __init__(self, tf_pub, tf_static_pub, message=None):
        self.tf_pub, self.tf_static_pub = tf_pub, tf_static_pub
        self.message = message or TFMessage
        self._static_sent = None

    def watched(self) -> bool:
        """Someone subscribes to /tf or /tf_static."""
        return (self.tf_pub.get_subscription_count() > 0
                or self.tf_static_pub.get_subscription_count() > 0)

    def send(self, frame_poses: dict, stamp) -> None:
        plate = transform_msg('plate', frame_poses['plate'], stamp)
        self.tf_pub.publish(self.message(transforms=[plate]))
        static = {k: v for k, v in frame_poses.items() if k != 'plate'}
        key = tuple((k, tuple(v.position), tuple(v.quaternion)) for k, v in static.items())
        if static and key != self._static_sent:
            self._static_sent = key
            self.tf_static_pub.publish(self.message(transforms=[
                transform_msg(k, v, stamp) for k, v in static.items()]))
