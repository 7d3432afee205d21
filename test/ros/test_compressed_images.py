"""Compressed images (image_transport's ``<camera>/image_raw/compressed``) into the marker
detector through the ROS graph: the corners of an exact synthetic marker sent as PNG and JPEG
against their closed-form truth, and an undecodable payload as a bad image (ERROR diagnostic,
counted) after which the node goes on detecting."""

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage
from std_msgs.msg import Header

from ros_helpers import Spinner
from stewart_vision.detection.synthetic import render_marker
from stewart_vision.ros.conversions import encode_compressed, ns_to_stamp, stamp_to_ns
from stewart_vision.ros.marker_detector import MarkerDetectorNode
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS

W, H = 320, 240
ERROR = 2


def true_corners():
    c, a = np.array([161.3, 118.7]), math.radians(12)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return c + np.array([[-40, -40], [40, -40], [40, 40], [-40, 40]]) @ rot.T


class Probe(Node):
    def __init__(self, context):
        super().__init__('compressed_probe', context=context)
        self.pub = self.create_publisher(CompressedImage,
                                         '/stewart/camera_a/image_raw/compressed', SENSOR_QOS)
        self.markers, self.diag = [], []
        self.create_subscription(PolygonStamped, '/stewart/camera_a/marker',
                                 self.markers.append, RESULT_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(
            (time.monotonic(), s) for s in m.status if 'camera_a' in s.name), 50)

    def marker(self, stamp_ns):
        hits = [m for m in self.markers if stamp_to_ns(m.header.stamp) == stamp_ns]
        return hits[0] if hits else None


def corner_error(msg, truth):
    got = np.array([[p.x, p.y] for p in msg.polygon.points])
    assert got.shape == (4, 2)
    return max(np.linalg.norm(got - t, axis=1).min() for t in truth)


def test_compressed_images_give_the_true_corners_and_garbage_is_a_bad_image(ros_context):
    truth = true_corners()
    image = render_marker(W, H, truth)
    det = MarkerDetectorNode(context=ros_context, parameter_overrides=[
        Parameter('cameras', value=['camera_a']),
        Parameter('image_transport', value='compressed')])
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [det, probe])
    n = [0]

    def send(make):
        """Publish until the detector answers this stamp (best effort: a first one may go)."""
        n[0] += 1
        stamp = n[0] * 50_000_000
        header = Header(stamp=ns_to_stamp(stamp), frame_id='camera_a_optical_frame')
        msg = make(header)
        deadline = time.monotonic() + 5.0
        while probe.marker(stamp) is None and time.monotonic() < deadline:
            probe.pub.publish(msg)
            spin.wait_for(lambda: probe.marker(stamp) is not None, 0.2)
        found = probe.marker(stamp)
        assert found is not None, f'no marker for {msg.format!r}'
        assert found.header.frame_id == 'camera_a_optical_frame'
        return found
    try:
        assert spin.wait_for(lambda: probe.pub.get_subscription_count() > 0, 10.0)
        png = send(lambda h: encode_compressed(image, h, 'png'))
        assert corner_error(png, truth) < 0.01, corner_error(png, truth)   # 0.0008 px
        jpeg = send(lambda h: encode_compressed(image, h, 'jpeg', 90))
        assert corner_error(jpeg, truth) < 0.1, corner_error(jpeg, truth)   # 0.02 px

        def garbage(h):
            return CompressedImage(header=h, format='rgb8; jpeg compressed bgr8',
                                   data=b'\xff\xd8 not a jpeg at all')
        t0 = time.monotonic()
        bad = send(garbage)
        assert list(bad.polygon.points) == []            # not found, with the image's stamp
        assert spin.wait_for(lambda: any(
            t >= t0 and s.level[0] == ERROR and 'bad image' in s.message
            for t, s in probe.diag), 2.0), [s.message for _, s in probe.diag[-3:]]
        values = {kv.key: kv.value for _, s in probe.diag[-1:] for kv in s.values}
        assert int(values['bad_images']) >= 1, values
        depth = send(lambda h: CompressedImage(header=h, format='16UC1; compressedDepth png',
                                               data=b'\x00' * 16))
        assert list(depth.polygon.points) == []
        again = send(lambda h: encode_compressed(image, h, 'png'))     # still working
        assert corner_error(again, truth) < 0.01
    finally:
        spin.stop()
