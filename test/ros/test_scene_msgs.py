"""The view's scene as ROS messages (stewart_vision.ros.scene_msgs): one RViz marker per
primitive after a DELETEALL, each at its pose with its size and colour, the transforms at the
frames' poses, and the camera frames on /tf_static only when they change."""

from types import SimpleNamespace

import numpy as np
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from stewart_vision.geometry.pose import Pose
from stewart_vision.ros.conversions import msg_to_pose
from stewart_vision.ros.scene_msgs import TfSender, marker_array, transform_msg
from stewart_vision.viz.scene import Entity, Primitive

STAMP = Time(sec=3, nanosec=5)
RED = (1.0, 0.0, 0.0, 1.0)


def entities():
    at = Pose.from_rpy(0.01, 0.02, 0.3, 0.1, -0.2, 0.3)
    plate = Entity('plate', (Primitive('cylinder', at, (0.2, 0.2, 0.01), RED),
                             Primitive('text', at, (0.05, 0.0, 0.0), RED, text='plate')))
    legs = Entity('legs', (Primitive('lines', Pose([0, 0, 0]), (0.004, 0.0, 0.0), RED,
                                     points=np.array([[0, 0, 0], [0, 0, 0.3]], float)),
                           Primitive('arrow', at, (0.1, 0.01, 0.0), RED)), 'camera_a_frame')
    return [plate, legs]


def test_one_marker_per_primitive_after_a_delete_all():
    out = marker_array(entities(), STAMP).markers
    assert out[0].action == Marker.DELETEALL and len(out) == 5
    cyl, text, lines, arrow = out[1:]
    assert [(m.ns, m.id) for m in out[1:]] == [('plate', 0), ('plate', 1), ('legs', 0),
                                               ('legs', 1)]
    assert [m.type for m in out[1:]] == [Marker.CYLINDER, Marker.TEXT_VIEW_FACING,
                                         Marker.LINE_LIST, Marker.ARROW]
    assert all(m.header.stamp == STAMP for m in out[1:])
    assert [m.header.frame_id for m in out[1:]] == ['base_link'] * 2 + ['camera_a_frame'] * 2
    assert msg_to_pose(cyl.pose).distance_to(entities()[0].primitives[0].pose)[0] < 1e-12
    assert (cyl.scale.x, cyl.scale.y, cyl.scale.z) == (0.2, 0.2, 0.01)
    assert (cyl.color.r, cyl.color.a) == (1.0, 1.0)
    assert text.text == 'plate' and text.scale.z == 0.05
    assert [(p.x, p.y, p.z) for p in lines.points] == [(0, 0, 0), (0, 0, 0.3)]
    assert lines.scale.x == 0.004
    assert (arrow.scale.x, arrow.scale.y) == (0.1, 0.01)
    assert abs(arrow.scale.z - 0.025) < 1e-12


def test_a_transform_is_the_childs_pose_in_the_parent_frame():
    pose = Pose.from_rpy(0.1, -0.2, 0.3, 0.4, 0.5, -0.6)
    t = transform_msg('plate', pose, STAMP)
    assert (t.header.frame_id, t.child_frame_id, t.header.stamp) == ('base_link', 'plate', STAMP)
    tr, q = t.transform.translation, t.transform.rotation
    back = Pose([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w])
    assert back.distance_to(pose)[0] < 1e-12


class Pub:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


def test_the_cameras_go_to_tf_static_only_when_they_change():
    tf, static = Pub(), Pub()
    sender = TfSender(tf, static, SimpleNamespace)     # tf2_msgs is not everywhere
    frames = {'plate': Pose([0, 0, 0.3]), 'camera_a_optical_frame': Pose([1, 0, 0.5])}
    for _ in range(3):
        sender.send(frames, STAMP)
    assert len(tf.sent) == 3 and len(static.sent) == 1
    assert [t.child_frame_id for t in tf.sent[0].transforms] == ['plate']
    assert [t.child_frame_id for t in static.sent[0].transforms] == ['camera_a_optical_frame']
    sender.send({**frames, 'camera_a_optical_frame': Pose([1, 0, 0.6])}, STAMP)
    assert len(static.sent) == 2
