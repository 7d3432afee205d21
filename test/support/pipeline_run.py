"""``pipeline`` in another process with a params file, an observer of its leg lengths, camera_a's
frames, the sim's per-tick ground truth and diagnostics, and the legs' errors against that
truth (the overload and webcam pipeline tests)."""

import subprocess
import sys
import time

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState

from repo_paths import ROOT
from ros_helpers import Spinner, exit_report
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.conversions import msg_to_pose, stamp_to_ns
from stewart_vision.ros.qos import SENSOR_QOS
from stewart_vision.sim.interpolation import PoseHistory

# The free-running tolerance of test_free_running (320x240, skew compensated).
LEG_TOLERANCE_M = 5e-4
LEG_RMS_TOLERANCE_M = 1.5e-4


class Observer(Node):
    """Leg lengths, camera_a's frames and the sim's per-tick ground truth, by arrival time."""

    def __init__(self, context):
        super().__init__('overload_observer', context=context)
        self.legs, self.frames, self.camera_status = [], [], []
        self.truth = PoseHistory(maxlen=100_000)
        self.create_subscription(JointState, '/stewart/leg_lengths',
                                 lambda m: self.legs.append((time.monotonic(), m)), 50)
        self.create_subscription(CameraInfo, '/stewart/camera_a/camera_info',
                                 lambda m: self.frames.append(time.monotonic()), SENSOR_QOS)
        self.create_subscription(
            PoseStamped, '/stewart/ground_truth/pose_tick',
            lambda m: self.truth.add(stamp_to_ns(m.header.stamp), msg_to_pose(m.pose)), 200)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 50)

    def _diagnostics(self, msg):
        self.camera_status += [(time.monotonic(), s) for s in msg.status
                               if s.name == 'camera_a: camera_a']


def run_pipeline(ctx, tmp_path, params, run_s):
    """Run ``pipeline`` with a params file for ``run_s`` s after its first leg length; the
    observer and the monotonic time of that first leg length."""
    path = tmp_path / 'overload.yaml'
    path.write_text(yaml.safe_dump(params))
    observer = Observer(ctx)
    spin = Spinner(ctx, [observer])
    proc = subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.pipeline', '--quiet',
                             '--duration', '120', '--ros-args', '--params-file', str(path)],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        started = spin.wait_for(lambda: len(observer.legs) >= 1, 90.0)
        t0 = time.monotonic()
        spin.wait_for(lambda: proc.poll() is not None, run_s)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        spin.stop()
    assert started, f'no leg lengths at all; pipeline stderr:\n{exit_report(err, 2000)}'
    assert proc.returncode == 0, f'pipeline exit {proc.returncode} at SIGTERM:\n' \
        f'{exit_report(err, 2000)}'
    return observer, t0


def leg_errors(observer, t0, t1):
    """Per leg-lengths message received in [t0, t1) and stamped within the observed ground
    truth: its largest leg error (m) against the truth at its stamp."""
    platform = load_platform()
    errors = []
    for t, msg in observer.legs:
        stamp = stamp_to_ns(msg.header.stamp)
        if not t0 <= t < t1 or stamp < (observer.truth.oldest_ns or 0):
            continue                # (before the observer's first tick)
        pose = observer.truth.at(stamp)
        assert pose is not None, 'a leg length stamped after the ground truth'
        truth = inverse_kinematics(platform, pose).extensions_m[0]
        errors.append(np.abs(np.array(msg.position) - truth).max())
    return errors
