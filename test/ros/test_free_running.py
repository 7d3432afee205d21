"""Free-running simulated cameras: the plate state at any instant, and the graph fusing
unsynchronised cameras (small images, loopback, the test run's own domain)."""

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, JointState

from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros.qos import SENSOR_QOS
from stewart_vision.ros.spinning import NodeThreads
from stewart_vision.sim.interpolation import FreeRunningClock, PoseHistory

MS = 1_000_000


def demo_ticks(platform, tick_s, seconds):
    """(stamp_ns, pose) of the physics on the sim's demo trajectory every tick_s."""
    from stewart_vision.sim.simulation import PlatformSimulation, demo_pose
    out = []
    with PlatformSimulation(platform, 16, 12) as sim:
        sim.set_pose(demo_pose(platform, 0.0))
        while sim.time < seconds:
            target = demo_pose(platform, sim.time + tick_s)
            sim.set_leg_targets(inverse_kinematics(platform, target).extensions_m[0])
            sim.step(tick_s)
            out.append((int(round(sim.time * 1e9)), sim.plate_pose()))
    return out


def test_interpolated_plate_state_is_within_a_micrometre_of_the_physics(platform):
    fine = demo_ticks(platform, 0.001, 3.0)             # 1 ms: the physics time step
    history = PoseHistory(maxlen=10_000)
    for stamp, pose in fine[9::10]:                     # the sim's 10 ms ticks
        history.add(stamp, pose)
    pos, rot = [], []
    for stamp, pose in fine[1000:-20]:                  # after the start-up transient
        d = history.at(stamp).distance_to(pose)
        pos.append(d[0])
        rot.append(d[1])
    # docs/design/time-and-sync.md: interpolation error of the free-running cameras' scene
    # state (~0.3 um).
    assert max(pos) < 1e-6 and max(rot) < 1e-5, (max(pos), max(rot))
    assert history.at(fine[0][0]) is None               # outside the samples: unknown


def test_free_running_clock_phase_jitter_and_restart():
    clock = FreeRunningClock(30.0, phase_s=0.011, jitter_s=0.002, seed='camera_b')
    times = []
    for now in range(1000 * MS, 2000 * MS, 10 * MS):    # 10 ms ticks
        t = clock.due(now, 990 * MS)
        if t is not None:
            assert t <= now
            times.append(t)
    period = round(1e9 / 30)
    k = np.round((np.array(times) - 11 * MS) / period)
    off = np.array(times) - 11 * MS - k * period
    assert np.all(np.abs(off) <= 2 * MS) and np.std(off) > 0.3 * MS
    assert np.all(np.diff(k) == 1)                      # one capture per period, none missed
    clock.reset()
    assert clock.due(500 * MS, 490 * MS) is None or clock.due(600 * MS) <= 600 * MS


def test_a_late_free_running_camera_takes_the_newest_capture_and_counts_the_rest():
    clock = FreeRunningClock(30.0)
    period = clock.period_ns
    assert clock.due(10 * period, 10 * period) == 10 * period
    # Five periods late: the newest capture time that is due, the four before it dropped.
    assert clock.due(15 * period + 1) == 15 * period
    assert clock.dropped == 4
    clock.drop()
    assert clock.dropped == 5
    assert clock.due(16 * period) == 16 * period and clock.dropped == 5


# --- through the ROS graph --------------------------------------------------------------------
PHASES = {'camera_a': 0.0, 'camera_b': 0.011, 'camera_c': 0.023}
RATE_HZ = 10.0
# Leg tolerance at 320x240 against the ground truth at each stamp: the triggered pipeline's
# 0.2 mm plus what the twist's noise adds over a skew of 23 ms (max 0.5 mm, RMS 0.15 mm).
LEG_TOLERANCE_M = 5e-4
LEG_RMS_TOLERANCE_M = 1.5e-4
# Leg rates (m/s) against the finite differences of the ground-truth leg lengths, and against
# the sim's slide velocities; measured at legs up to 35 mm/s: max 1.6, RMS 0.9 and 2.6 mm/s.
LEG_RATE_TOLERANCE_MPS = 5e-3
LEG_RATE_RMS_TOLERANCE_MPS = 2e-3
LEG_RATE_SLIDE_TOLERANCE_MPS = 6e-3


class Listener(Node):
    def __init__(self, context, platform):
        super().__init__('free_running_listener', context=context)
        self.platform = platform
        self.legs, self.twists = [], []
        self.frames = {c: [] for c in PHASES}
        self.truth = PoseHistory(maxlen=100_000)
        self.create_subscription(JointState, '/stewart/leg_lengths',
                                 lambda m: self.legs.append((time.monotonic(), m)), 10)
        self.create_subscription(TwistStamped, '/stewart/twist', self.twists.append, 10)
        self.truth_legs = []
        self.create_subscription(JointState, '/stewart/ground_truth/leg_lengths',
                                 self.truth_legs.append, 50)
        self.create_subscription(PoseStamped, '/stewart/ground_truth/pose_tick', self._tick,
                                 50)
        for cam in PHASES:
            self.create_subscription(
                CameraInfo, f'/stewart/{cam}/camera_info',
                lambda m, c=cam: self.frames[c].append(
                    (time.monotonic(), m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
                SENSOR_QOS)

    def _tick(self, msg):
        from stewart_vision.ros.conversions import msg_to_pose, stamp_to_ns
        self.truth.add(stamp_to_ns(msg.header.stamp), msg_to_pose(msg.pose))

    def leg_truth(self, stamp_ns):
        pose = self.truth.at(stamp_ns)
        return None if pose is None else inverse_kinematics(self.platform, pose).extensions_m[0]


def free_running_graph(context):
    from stewart_vision.ros.camera import CameraNode
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.ros.sim import SimNode
    small = [Parameter('width', value=320), Parameter('height', value=240)]
    sim_time = [Parameter('use_sim_time', value=True)]
    nodes = [SimNode(context=context, parameter_overrides=small)]
    for cam, phase in PHASES.items():
        nodes.append(CameraNode(camera_name=cam, context=context, parameter_overrides=[
            *small, *sim_time, Parameter('camera_name', value=cam),
            Parameter('mujoco.trigger', value='free_running'),
            Parameter('rate_hz', value=RATE_HZ), Parameter('mujoco.phase_s', value=phase),
            Parameter('mujoco.jitter_s', value=0.001)]))
    # max_age_s: this shared 2-core test machine delays markers by up to 0.5 s of sim time.
    nodes.append(MarkerDetectorNode(context=context, parameter_overrides=sim_time))
    nodes.append(PoseEstimatorNode(context=context, parameter_overrides=[
        *sim_time, Parameter('max_age_s', value=2.0)]))
    nodes.append(InverseKinematicsNode(context=context, parameter_overrides=sim_time))
    return nodes


@pytest.fixture
def graph(ros_context):
    platform = load_platform()
    listener = Listener(ros_context, platform)
    g = NodeThreads([*free_running_graph(ros_context), listener], ros_context)
    yield g, listener
    g.stop()


def legs_in(listener, t0, t1):
    return [m for t, m in listener.legs if t0 <= t < t1]


def test_free_running_cameras_give_leg_lengths_for_the_frame_sets_at_their_stamps(graph):
    g, listener = graph
    assert g.wait_for(lambda: len(listener.legs) >= 5, 60.0), 'no leg lengths'
    t0 = time.monotonic()

    def frame_sets(t1):
        # The frame sets in [t0, t1): one per period of the camera with the fewest frames.
        return min(sum(1 for t, _ in listener.frames[c] if t0 <= t < t1) for c in PHASES)

    assert g.wait_for(lambda: frame_sets(time.monotonic()) >= 25, 120.0)
    t1 = time.monotonic()
    g.wait_for(lambda: False, 1.0)          # the sets of the last frames are still on the way
    legs = legs_in(listener, t0, t1 + 1.0)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in legs]
    sets = frame_sets(t1)
    est = next(n for n in g.nodes if n.get_name() == 'pose_estimator')
    assert len(legs) >= 0.95 * sets, (len(legs), sets, est.sync.stats, est.rejected,
                                      est.last_reason)
    errors = []
    for msg, stamp in zip(legs, stamps):
        truth = listener.leg_truth(stamp)
        assert truth is not None, 'leg lengths carry a stamp outside the ground truth'
        errors.append(np.abs(np.array(msg.position) - truth).max())
    assert max(errors) < LEG_TOLERANCE_M, max(errors)
    assert np.sqrt(np.mean(np.square(errors))) < LEG_RMS_TOLERANCE_M, errors
    # Each set is stamped at its newest camera: camera_c's phase (23 ms), +-1 ms jitter.
    phase = (np.array(stamps) % (10**9 // int(RATE_HZ))) / 1e6
    assert np.all(np.abs(phase - 23.0) <= 1.5), phase
    assert len(listener.twists) >= 0.9 * len(legs)
    assert all(t.header.frame_id == 'base_link' for t in listener.twists)


def test_leg_velocities_follow_the_ground_truth_leg_rates_at_their_stamps(graph):
    """leg_lengths' velocity (the estimator's twist through the leg Jacobian) against the
    finite differences of the sim's ground-truth leg lengths (ground_truth/leg_lengths, 10 Hz
    of sim time, interpolated at each stamp), and against the velocity that message carries
    (MuJoCo's slide velocities: they also carry the servo's small vibration about the
    plate's motion, so the bound is looser). A velocity only comes with the twist of its own
    stamp (skewed sets are published from the motion window's third set on: all have one)."""
    g, listener = graph
    assert g.wait_for(lambda: sum(1 for _, m in listener.legs if m.velocity) >= 30, 120.0), \
        f'{len(listener.legs)} leg lengths, none or few with velocity'
    g.wait_for(lambda: False, 0.5)       # the twists of the last legs are still on the way
    legs = [m for _, m in listener.legs]
    twist_stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in listener.twists}
    truth = sorted(listener.truth_legs, key=lambda m: m.header.stamp.sec * 10**9
                   + m.header.stamp.nanosec)
    t = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in truth]) / 1e9
    pos = np.array([m.position for m in truth])
    slide = np.array([m.velocity for m in truth])
    assert pos.shape == slide.shape and len(t) >= 20
    fd_t, fd = t[1:-1], (pos[2:] - pos[:-2]) / (t[2:] - t[:-2])[:, None]
    errors, slide_errors, speeds = [], [], []
    for msg in legs[:-2]:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if not msg.velocity:
            continue
        assert len(msg.velocity) == 6 and stamp in twist_stamps, 'a velocity without its twist'
        s = stamp[0] + stamp[1] / 1e9
        if not fd_t[0] <= s <= fd_t[-1]:
            continue
        got = np.array(msg.velocity)
        expected = np.array([np.interp(s, fd_t, fd[:, i]) for i in range(6)])
        errors.append(np.abs(got - expected).max())
        slide_errors.append(np.abs(got - [np.interp(s, t, slide[:, i])
                                          for i in range(6)]).max())
        speeds.append(np.abs(expected).max())
    print(f'leg rates: {len(errors)} judged, max {max(errors):.5f} m/s, RMS '
          f'{np.sqrt(np.mean(np.square(errors))):.5f} m/s, against the slides max '
          f'{max(slide_errors):.5f}, fastest leg {max(speeds):.4f} m/s')
    assert len(errors) >= 20 and max(speeds) > 0.01    # the demo moves the legs
    assert max(errors) < LEG_RATE_TOLERANCE_MPS, errors
    assert np.sqrt(np.mean(np.square(errors))) < LEG_RATE_RMS_TOLERANCE_MPS, errors
    assert max(slide_errors) < LEG_RATE_SLIDE_TOLERANCE_MPS, slide_errors


def test_a_stopped_camera_stops_the_legs_within_two_periods_and_its_return_restarts_them(
        graph):
    g, listener = graph
    assert g.wait_for(lambda: len(listener.legs) >= 5, 60.0), 'no leg lengths'
    index = next(i for i, n in enumerate(g.nodes) if n.get_name() == 'camera_c')
    assert g.stop_node(index)
    stopped = time.monotonic()
    g.wait_for(lambda: False, 0.5)
    last_c = max(s for _, s in listener.frames['camera_c'])
    g.wait_for(lambda: False, 2.0)
    period_ns = int(1e9 / RATE_HZ)
    after = [m for t, m in listener.legs if t > stopped]
    late = [m for m in after
            if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec > last_c + 2 * period_ns]
    assert late == [], f'{len(late)} leg lengths without camera_c'
    restarted = time.monotonic()
    g.start_node(index)
    assert g.wait_for(lambda: len([1 for t, _ in listener.legs if t > restarted]) >= 5, 20.0), \
        'no leg lengths after camera_c came back'


def test_three_file_cameras_on_their_own_timers_give_leg_lengths(ros_context, tmp_path):
    """The issue's user route: three folders of rendered frames replayed by ``backend: file``
    (free-running timers, wall clock) with camera_info and extrinsics files."""
    import cv2
    from stewart_vision.camera.model import extrinsics_to_yaml, save_camera_info
    from stewart_vision.geometry.pose import Pose
    from stewart_vision.ros.camera import CameraNode
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.sim.simulation import PlatformSimulation
    platform = load_platform()
    pose = Pose.from_rpy(*(platform.home_pose.position + [0.004, -0.003, 0.005]),
                         0.03, -0.02, 0.01)
    with PlatformSimulation(platform, 320, 240) as sim:
        sim.set_pose(pose)
        cameras = sim.cameras()
        for cam in PHASES:
            (tmp_path / cam).mkdir()
            for i in range(3):
                cv2.imwrite(str(tmp_path / cam / f'{i}.png'), sim.render(cam)[..., ::-1])
            save_camera_info(cameras[cam], str(tmp_path / f'{cam}.yaml'))
    (tmp_path / 'extrinsics.yaml').write_text(
        extrinsics_to_yaml({c: m.pose for c, m in cameras.items()}))
    nodes = [CameraNode(camera_name=cam, context=ros_context, parameter_overrides=[
        Parameter('camera_name', value=cam), Parameter('backend', value='file'),
        Parameter('file.path', value=str(tmp_path / cam)), Parameter('rate_hz', value=10.0),
        Parameter('camera_info_file', value=str(tmp_path / f'{cam}.yaml')),
        Parameter('extrinsics_file', value=str(tmp_path / 'extrinsics.yaml'))])
        for cam in PHASES]
    nodes += [MarkerDetectorNode(context=ros_context), PoseEstimatorNode(context=ros_context),
              InverseKinematicsNode(context=ros_context)]
    listener = Listener(ros_context, platform)
    g = NodeThreads([*nodes, listener], ros_context)
    try:
        assert g.wait_for(lambda: len(listener.legs) >= 15, 60.0), \
            f'{len(listener.legs)} leg lengths from three free-running file cameras'
    finally:
        g.stop()
    truth = inverse_kinematics(platform, pose).extensions_m[0]
    errors = [np.abs(np.array(m.position) - truth).max() for _, m in listener.legs]
    assert max(errors) < LEG_TOLERANCE_M, errors
