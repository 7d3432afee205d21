"""The whole pipeline on the simulation, heard by independent subscribers."""

import time
from types import SimpleNamespace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ros_helpers import Spinner
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.pipeline import build_nodes
from stewart_vision.geometry.platform import LEG_NAMES, load_platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.sim.simulation import PlatformSimulation

SMALL = [Parameter('width', value=320), Parameter('height', value=240)]
# Stated tolerance of the pipeline at 320x240 against the simulator's ground truth (m).
LEG_TOLERANCE_M = 2e-4


class Listener(Node):
    def __init__(self, context):
        super().__init__('independent_listener', context=context)
        self.legs, self.truth, self.diag = [], {}, []
        self.create_subscription(JointState, '/stewart/leg_lengths',
                                 lambda m: self.legs.append((time.monotonic(), m)), RESULT_QOS)
        self.create_subscription(JointState, '/stewart/ground_truth/leg_lengths',
                                 lambda m: self.truth.__setitem__(
                                     stamp_to_ns(m.header.stamp), np.array(m.position)),
                                 RESULT_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)


def opts(**kw):
    return SimpleNamespace(**{'no_sim': False, 'closed_loop': False, 'quiet': True, **kw})


def test_leg_lengths_from_real_frames_match_ground_truth_and_stop_without_a_camera(ros_context):
    nodes = build_nodes(opts(), context=ros_context, overrides=SMALL)
    listener = Listener(ros_context)
    spin = Spinner(ros_context, [*nodes, listener])
    try:
        assert spin.wait_for(lambda: len(listener.legs) >= 15, 60.0), 'no leg lengths'
        received = list(listener.legs)
        # Stop camera_c: from then on no frame set is complete.
        camera_c = next(n for n in nodes if n.get_name() == 'camera_c')
        index = spin.nodes.index(camera_c)
        assert spin.stop_node(index)
        stopped_at = time.monotonic()
        time.sleep(2.5)
        after = [m for t, m in listener.legs if t > stopped_at + 0.5]
        # The estimator's last statuses (every node reports, four times a second).
        diag = [s for a in listener.diag for s in a.status
                if 'pose_estimator' in s.name][-3:]
    finally:
        spin.stop()
    matched = 0
    for _, msg in received:
        assert list(msg.name) == list(LEG_NAMES) and len(msg.position) == 6
        stamp = stamp_to_ns(msg.header.stamp)
        assert stamp in listener.truth, 'leg lengths carry a stamp no frame had'
        err = np.abs(np.array(msg.position) - listener.truth[stamp])
        assert err.max() < LEG_TOLERANCE_M, err
        matched += 1
    assert matched >= 15
    assert after == [], f'{len(after)} leg lengths published with a camera stopped'
    assert any('camera_c' in s.message for s in diag), [s.message for s in diag]


def open_loop_error(platform, target):
    """How far the plate sits from target when the legs are simply commanded IK(target)."""
    with PlatformSimulation(platform, 16, 12) as sim:
        sim.set_leg_targets(inverse_kinematics(platform, target).extensions_m[0])
        sim.step(3.0)
        return sim.plate_pose().distance_to(target)[0]


def test_closed_loop_holds_a_target_pose_with_vision_feedback_only(ros_context):
    platform = load_platform()
    offset, rpy = np.array([0.004, -0.003, 0.006]), np.array([0.03, -0.02, 0.01])
    target = Pose.from_rpy(*(platform.home_pose.position + offset), *rpy)
    overrides = SMALL + [Parameter('target_xyz_m', value=offset.tolist()),
                         Parameter('target_rpy_rad', value=rpy.tolist())]
    nodes = build_nodes(opts(closed_loop=True), context=ros_context, overrides=overrides)
    sim = nodes[0]
    listener = Listener(ros_context)
    spin = Spinner(ros_context, [*nodes, listener])
    try:
        spin.wait_for(lambda: False, 12.0)
        errors = []
        for _ in range(10):
            errors.append(sim.sim.plate_pose().distance_to(target)[0])
            time.sleep(0.1)
    finally:
        spin.stop()
    sag = open_loop_error(platform, target)
    # The servos alone sag by about a millimetre under gravity; the vision loop removes it.
    assert sag > 5e-4
    assert max(errors) < 1e-4, f'closed-loop error {max(errors) * 1e3:.3f} mm'


def test_paper_method_runs_in_the_pipeline(ros_context):
    overrides = SMALL + [Parameter('method', value='paper')]
    nodes = build_nodes(opts(), context=ros_context, overrides=overrides)
    listener = Listener(ros_context)
    spin = Spinner(ros_context, [*nodes, listener])
    try:
        assert spin.wait_for(lambda: len(listener.legs) >= 10, 60.0), 'no leg lengths'
    finally:
        spin.stop()
    errors = [np.array(m.position) - listener.truth[stamp_to_ns(m.header.stamp)]
              for _, m in listener.legs if stamp_to_ns(m.header.stamp) in listener.truth]
    assert len(errors) >= 10
    # The paper's method is coarser than multiview (docs/performance.md: legs 0.08 mm RMS at
    # 1280x960).
    assert np.sqrt(np.mean(np.square(errors))) < 1e-3


def test_the_detector_learns_the_sim_cameras_jpeg_quality(ros_context):
    def quality(overrides):
        nodes = build_nodes(opts(), context=ros_context, overrides=SMALL + overrides)
        try:
            det = next(n for n in nodes if n.get_name() == 'marker_detector')
            return det.p['detector.jpeg_quality'], det.config.jpeg_quality
        finally:
            for n in nodes:
                n.destroy_node()
    mjpeg = [Parameter('mujoco.encoding', value='mjpeg'), Parameter('mujoco.jpeg_quality',
                                                                    value=60)]
    assert quality(mjpeg) == (60, 60)
    assert quality([Parameter('mujoco.encoding', value='yuyv')]) == (0, 0)
    # a quality the detector is told itself stands, 0 (the fit off) included
    assert quality(mjpeg + [Parameter('detector.jpeg_quality', value=70)]) == (70, 70)
    assert quality(mjpeg + [Parameter('detector.jpeg_quality', value=0)]) == (0, 0)
