"""Simulated cameras asked for more frames than the renderer sustains, through ``pipeline`` in
another process (the user's route; loopback, this run's domain): a late camera drops capture
instants as a real one does, so the leg lengths keep coming at the achieved rate and match the
ground truth at their stamps."""

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.conversions import msg_to_pose, stamp_to_ns
from stewart_vision.ros.qos import SENSOR_QOS
from stewart_vision.sim.interpolation import PoseHistory

# Three 320x240 renders cost this 2-core machine 30-70 ms a set: 90 Hz (the sim ticks at
# 100 Hz) asks for several times what it renders, in both trigger modes.
RATE_HZ = 90.0
RUN_S = 14.0                   # legs are judged over the last WATCH_S of the run
WATCH_S = 8.0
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


def run_pipeline(ctx, tmp_path, params, run_s=RUN_S):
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
    assert started, f'no leg lengths at all; pipeline stderr:\n{err[-2000:]}'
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


def check_legs_keep_coming(observer, t0):
    """Over the last WATCH_S s: leg lengths in every second, at the achieved frame rate, each
    within the tolerance of the ground truth at its stamp."""
    t1 = t0 + RUN_S
    watch = [(t, m) for t, m in observer.legs if t1 - WATCH_S <= t < t1]
    frames = sum(1 for t in observer.frames if t1 - WATCH_S <= t < t1)
    per_second = [sum(1 for t, _ in watch if t1 - WATCH_S + s <= t < t1 - WATCH_S + s + 1)
                  for s in range(int(WATCH_S))]
    assert min(per_second) > 0, f'leg lengths stopped: {per_second} per second, ' \
        f'{frames} camera_a frames'
    assert len(watch) >= 0.5 * frames, (len(watch), frames, per_second)
    errors = leg_errors(observer, t1 - WATCH_S, t1)
    assert max(errors) < LEG_TOLERANCE_M, max(errors)
    assert np.sqrt(np.mean(np.square(errors))) < LEG_RMS_TOLERANCE_M, errors
    # The camera says it drops frames (WARN), and how many.
    said = [s for t, s in observer.camera_status if t1 - WATCH_S <= t < t1]
    assert said and all(s.level == b'\x01' and 'dropping' in s.message for s in said), \
        [(s.level, s.message) for s in said]
    dropped = [int(v.value) for v in said[-1].values if v.key == 'frames_dropped']
    assert dropped and dropped[0] > 0, said[-1].values


SMALL = {'width': 320, 'height': 240}


@pytest.mark.parametrize('params', [
    {'/**': {'ros__parameters': {**SMALL, 'mujoco': {'trigger': 'free_running'},
                                 'rate_hz': RATE_HZ}},
     '/**/camera_b': {'ros__parameters': {'mujoco': {'phase_s': 0.011}}},
     '/**/camera_c': {'ros__parameters': {'mujoco': {'phase_s': 0.023}}}},
    # lockstep off (pipeline has it on): sim time keeps to wall time, the cameras drop.
    {'/**': {'ros__parameters': {**SMALL, 'frame_rate_hz': RATE_HZ, 'lockstep': False}}},
], ids=['free_running', 'sync'])
def test_cameras_that_cannot_keep_their_rate_drop_frames_and_legs_keep_coming(
        ros_context, tmp_path, params):
    observer, t0 = run_pipeline(ros_context, tmp_path, params)
    check_legs_keep_coming(observer, t0)
