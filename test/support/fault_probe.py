"""What the fault-injection tests (test/ros/test_faults_*.py, issue 10) share: a probe node
that feeds a node and hears its outputs and /diagnostics, a background feeder of frames, and
the frame and camera they use.

One test per fault, small images, loopback, this run's domain. Each test first shows the fault
happening (on the unfixed path: the raw core call the node used to make, or, where only the
node could show it, the docstring says how the test failed before the fix), then the graph's
answer: no crash, a diagnostic at the right level within 1 s, nothing invalid published, and
recovery once the fault ends.
"""

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header

from stewart_vision.camera.model import CameraModel
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.detection.synthetic import render_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.conversions import camera_info_msg, image_to_msg, ns_to_stamp
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
W, H = 160, 120
OK, WARN, ERROR = 0, 1, 2
# How soon a fault must show on /diagnostics.
DETECT_S = 1.0


def marker_image() -> np.ndarray:
    """A 160x120 frame with a slanted 50 px square marker (an exact synthetic render)."""
    c = np.array([80.0, 60.0])
    a = math.radians(15)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    corners = c + (np.array([[-25, -25], [25, -25], [25, 25], [-25, 25]]) @ rot.T)
    return render_marker(W, H, corners)


def camera(name='camera_a') -> CameraModel:
    return nominal_cameras(load_platform(), W, H)[name]


class Probe(Node):
    """Feeds images/camera_info/poses and hears markers, legs and /diagnostics."""

    def __init__(self, context, cameras=('camera_a',)):
        super().__init__('fault_probe', context=context)
        self.image_pub = {c: self.create_publisher(Image, f'/stewart/{c}/image_raw', SENSOR_QOS)
                          for c in cameras}
        self.info_pub = {c: self.create_publisher(CameraInfo, f'/stewart/{c}/camera_info',
                                                  SENSOR_QOS) for c in cameras}
        self.pose_pub = self.create_publisher(PoseStamped, '/stewart/pose', RESULT_QOS)
        self.markers = {c: [] for c in cameras}
        for c in cameras:
            self.create_subscription(PolygonStamped, f'/stewart/{c}/marker',
                                     lambda m, c=c: self.markers[c].append(
                                         (time.monotonic(), len(m.polygon.points))), RESULT_QOS)
        self.legs = []
        self.create_subscription(JointState, '/stewart/leg_lengths',
                                 lambda m: self.legs.append((time.monotonic(), m)), RESULT_QOS)
        self.diag = []
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(
            (time.monotonic(), s) for s in m.status), 50)

    def status(self, name_part: str, since: float = 0.0):
        """The latest diagnostic whose name contains name_part, received after ``since``."""
        hits = [s for t, s in self.diag if name_part in s.name and t >= since]
        return hits[-1] if hits else None

    def first_level(self, name_part: str, level: int, since: float):
        """Seconds from ``since`` to the first status of that name at ``level`` (or None)."""
        for t, s in self.diag:
            if t >= since and name_part in s.name and s.level[0] == level:
                return t - since
        return None


def wait_level(spin, probe, name_part, level, since, timeout_s=DETECT_S + 0.5):
    spin.wait_for(lambda: probe.first_level(name_part, level, since) is not None, timeout_s)
    return probe.first_level(name_part, level, since)


class Feeder:
    """Publishes a frame (and camera_info) per camera from a background thread at ~20 Hz."""

    def __init__(self, probe, cams):
        import threading
        self.probe, self.on = probe, {c: True for c in cams}
        self.info = {c: camera_info_msg(camera(c), Header()) for c in cams}
        self.image = {c: marker_image() for c in cams}
        self.encoding = {c: 'rgb8' for c in cams}
        self.stop = False
        self.n = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop:
            self.n += 1
            header = Header(stamp=ns_to_stamp(self.n * 50_000_000),
                            frame_id='camera_optical_frame')
            for c, on in self.on.items():
                if not on:
                    continue
                msg = image_to_msg(self.image[c], header)
                msg.encoding = self.encoding[c]
                info = self.info[c]
                info.header = header
                self.probe.image_pub[c].publish(msg)
                self.probe.info_pub[c].publish(info)
            time.sleep(0.05)

    def close(self):
        self.stop = True
        self.thread.join(timeout=2.0)
