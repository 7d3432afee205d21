"""Fault injection (issue 10): one test per fault, small images, loopback, this run's domain.

Each test first shows the fault happening (on the unfixed path: the raw core call the node used
to make, or, where only the node could show it, the docstring says how the test failed before
the fix), then the graph's answer: no crash, a diagnostic at the right level within 1 s,
nothing invalid published, and recovery once the fault ends. The estimator's time policy
(future stamps, clock jumps: issue 10 items 2 and 3) is tested with the estimator.
"""

import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.camera.model import CameraModel, camera_info_problem
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.detection.detector import DetectorConfig, detect_marker
from stewart_vision.detection.synthetic import render_marker
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import LEG_NAMES, load_platform, platform_from_dict
from stewart_vision.geometry.pose import Pose
from stewart_vision.ros.conversions import (camera_info_msg, image_to_msg, msg_to_pose,
                                            ns_to_stamp, pose_to_msg, stamp_to_ns)
from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
from stewart_vision.ros.marker_detector import MarkerDetectorNode
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.sim import SimNode
from stewart_vision.yaml_files import read_yaml_mapping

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


def detector(ctx, cameras=('camera_a',), **extra):
    params = [Parameter('cameras', value=list(cameras))]
    params += [Parameter(k, value=v) for k, v in extra.items()]
    return MarkerDetectorNode(context=ctx, parameter_overrides=params)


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


# --- 1. a runtime parameter change must not kill the detector ---------------------------------
BAD_DETECTOR_VALUES = [('detector.colour_weights', [1.0]),
                       ('detector.colour_weights', [0.0, 0.0, 0.0]),
                       ('detector.colour_weights', [float('nan'), 1.0, -0.5]),
                       ('detector.score_threshold', 0.0)]


def test_bad_detector_parameters_are_refused_and_the_detector_keeps_working(ros_context):
    """Before: the callback applied the values and DetectorConfig.validate() raised inside
    it, which killed marker_detector (and exited pipeline with 0). The raw core call below is
    what the callback ran; now the node refuses each value with the reason and keeps going."""
    from rclpy.parameter_client import AsyncParameterClient
    for name, value in BAD_DETECTOR_VALUES:          # the fault: the core refuses each value
        field = name.split('.', 1)[1]
        kwargs = {field: tuple(value) if isinstance(value, list) else value}
        with pytest.raises(ValueError):
            DetectorConfig(**kwargs).validate()
    node = detector(ros_context)
    probe = Probe(ros_context)
    client = AsyncParameterClient(probe, '/stewart/marker_detector')
    spin = Spinner(ros_context, [node, probe])
    feeder = Feeder(probe, ['camera_a'])
    try:
        assert client.wait_for_services(timeout_sec=10.0)
        assert spin.wait_for(lambda: probe.markers['camera_a'], 15.0)
        before = node.config
        for name, value in BAD_DETECTOR_VALUES:
            future = client.set_parameters([Parameter(name, value=value)])
            assert spin.wait_for(future.done, 5.0), name
            result = future.result().results[0]
            assert not result.successful, (name, value)
            assert result.reason, 'a refusal says why'
            assert node.config is before and node.p[name] != value
        # Still detecting after all refusals.
        t0 = time.monotonic()
        assert spin.wait_for(lambda: any(t > t0 and n == 4
                                         for t, n in probe.markers['camera_a']), 3.0)
        # Recovery: a good value is applied.
        future = client.set_parameters([Parameter('detector.score_threshold', value=35.0)])
        assert spin.wait_for(future.done, 5.0)
        assert future.result().results[0].successful
        assert node.config.score_threshold == 35.0
    finally:
        feeder.close()
        spin.stop()


# --- 2. camera_info with NaN or huge distortion --------------------------------------------------
def test_bad_camera_info_is_refused_and_a_good_one_clears_it(ros_context):
    """The fault, on the raw path the detector took: a lens built from k1 = 1e6 makes every
    detection fail (before, it was kept for good: "not_square" until restart, and an all-zero D
    afterwards did not replace it). Now the info is refused (WARN), markers keep coming, and a
    good camera_info clears the warning."""
    cam = camera()
    img = marker_image()
    broken = CameraModel('camera_a', W, H, cam.k, [1e6, 0, 0, 0, 0])
    assert not detect_marker(img, DetectorConfig(), lens=broken).found
    assert detect_marker(img, DetectorConfig()).found
    for d in ([float('nan'), 0, 0, 0, 0], [1e6, 0, 0, 0, 0]):
        assert camera_info_problem(W, H, cam.k.ravel(), d)
    assert camera_info_problem(W, H, cam.k.ravel(), [-0.2, 0.05, 0, 0, 0]) is None

    node = detector(ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    feeder = Feeder(probe, ['camera_a'])
    try:
        assert spin.wait_for(lambda: (s := probe.status('camera_a')) and s.level[0] == OK,
                             15.0)
        for d in ([float('nan'), 0.0, 0.0, 0.0, 0.0], [1e6, 0.0, 0.0, 0.0, 0.0]):
            bad = camera_info_msg(cam, Header())
            bad.d = d
            feeder.info['camera_a'] = bad
            t0 = time.monotonic()
            dt = wait_level(spin, probe, 'camera_a', WARN, t0)
            assert dt is not None and dt <= DETECT_S
            assert 'camera_info refused' in probe.status('camera_a').message
            # Not blinded: the marker is still found with the last good (no) lens.
            assert spin.wait_for(lambda: any(t > t0 + 0.3 and n == 4
                                             for t, n in probe.markers['camera_a']), 2.0)
            assert node.state['camera_a'].lens is None
        feeder.info['camera_a'] = camera_info_msg(cam, Header())      # the fault ends
        t1 = time.monotonic()
        assert spin.wait_for(lambda: probe.first_level('camera_a', OK, t1 + 1.1), 3.5)
    finally:
        feeder.close()
        spin.stop()


# --- 3. diagnostics that tell the truth ---------------------------------------------------------
def test_a_camera_that_stops_is_an_error_within_a_second_never_found(ros_context):
    """Before: the detector said camera_b "found" after camera_b died (its status was the last
    detection's); now a camera without images is ERROR within 1 s and OK again when it is
    back."""
    node = detector(ros_context, cameras=('camera_a', 'camera_b'))
    probe = Probe(ros_context, cameras=('camera_a', 'camera_b'))
    spin = Spinner(ros_context, [node, probe])
    feeder = Feeder(probe, ['camera_a', 'camera_b'])
    try:
        assert spin.wait_for(lambda: all((s := probe.status(c)) and s.level[0] == OK
                                         for c in ('camera_a', 'camera_b')), 15.0)
        feeder.on['camera_b'] = False                              # camera_b dies
        t0 = time.monotonic()
        dt = wait_level(spin, probe, 'camera_b', ERROR, t0)
        assert dt is not None and dt <= DETECT_S, dt
        assert 'no images' in probe.status('camera_b').message
        time.sleep(max(0.0, t0 + DETECT_S + 0.6 - time.monotonic()))   # reports after 1 s
        late = [s for t, s in probe.diag if t > t0 + DETECT_S and 'camera_b' in s.name]
        assert late and all(s.level[0] == ERROR and s.message != 'found' for s in late)
        assert probe.status('camera_a').level[0] == OK
        feeder.on['camera_b'] = True                               # and comes back
        t1 = time.monotonic()
        assert wait_level(spin, probe, 'camera_b', OK, t1) is not None
    finally:
        feeder.close()
        spin.stop()


def test_after_one_bad_image_not_found_is_a_warning_again(ros_context):
    """Before: one bad image made every later "not found" of that camera ERROR (the level
    looked at the error count). Now the bad image is ERROR while recent, then "not found" is
    WARN."""
    node = detector(ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    feeder = Feeder(probe, ['camera_a'])
    try:
        assert spin.wait_for(lambda: (s := probe.status('camera_a')) and s.level[0] == OK, 15.0)
        feeder.on['camera_a'] = False
        t0 = time.monotonic()
        bad = image_to_msg(marker_image(), Header(stamp=ns_to_stamp(10**12)))
        bad.encoding = '16UC1'                                      # a bad image
        for _ in range(3):
            probe.image_pub['camera_a'].publish(bad)
            time.sleep(0.05)
        feeder.image['camera_a'] = np.full((H, W, 3), 128, np.uint8)   # then no marker
        feeder.on['camera_a'] = True
        dt = wait_level(spin, probe, 'camera_a', ERROR, t0)
        assert dt is not None and dt <= DETECT_S
        assert spin.wait_for(lambda: probe.first_level('camera_a', WARN, t0 + 1.0), 2.5)
        assert 'bad_images' in {v.key for v in probe.status('camera_a').values}
        time.sleep(max(0.0, t0 + 2.2 - time.monotonic()))
        after = [s for t, s in probe.diag if t > t0 + 1.5 and 'camera_a' in s.name]
        assert after and all(s.level[0] == WARN for s in after), [s.message for s in after]
    finally:
        feeder.close()
        spin.stop()


def test_ik_without_poses_is_an_error_not_publishing(ros_context):
    """Before: the IK said "publishing" with nothing to publish (its status was the last
    problem, and there was none)."""
    node = InverseKinematicsNode(context=ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    try:
        t0 = time.monotonic()
        dt = wait_level(spin, probe, 'inverse_kinematics', ERROR, t0)
        assert dt is not None and dt <= DETECT_S
        assert 'no leg lengths published' in probe.status('inverse_kinematics').message
        assert probe.legs == []
    finally:
        spin.stop()


def test_a_camera_whose_sim_stops_reports_no_frames_as_an_error(ros_context):
    """Camera and sim report the rate of what they publish (before: the camera had no
    diagnostics, the sim said "running" whatever it published). The sim's executor is stopped:
    the camera's status is ERROR "no frames published" within 1 s."""
    from stewart_vision.ros.camera import CameraNode
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('frame_rate_hz', value=10.0)])
    cam = CameraNode(camera_name='camera_a', context=ros_context, parameter_overrides=[
        Parameter('camera_name', value='camera_a'), Parameter('width', value=W),
        Parameter('height', value=H)])
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [sim, cam, probe])
    try:
        assert spin.wait_for(lambda: (s := probe.status('camera_a: camera_a')) is not None and
                             s.level[0] == OK, 20.0)
        assert spin.wait_for(lambda: (s := probe.status('sim: simulation')) is not None and
                             s.level[0] in (OK, WARN), 5.0)
        assert spin.stop_node(0)                        # the sim stops
        t0 = time.monotonic()
        dt = wait_level(spin, probe, 'camera_a: camera_a', ERROR, t0)
        assert dt is not None and dt <= DETECT_S, dt
        assert 'no frames published' in probe.status('camera_a: camera_a').message
    finally:
        spin.stop()


# --- 4. the IK trusts any pose ----------------------------------------------------------------
def pose_msg(platform, stamp_ns=1_000_000_000, frame='base_link', scale=1.0):
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp_ns), frame
    msg.pose = pose_to_msg(Pose.from_rpy(0.002, -0.001, platform.home_height_m + 0.003,
                                         0.01, 0.02, -0.01))
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = o.x * scale, o.y * scale, o.z * scale, o.w * scale
    return msg


def test_ik_refuses_zero_stamps_foreign_frames_and_non_unit_quaternions(ros_context):
    """The fault, on the raw path the node took: a quaternion scaled by 1.001 became a Pose
    without complaint (silently normalised) and then legs; stamp and frame were never looked
    at. Now each is refused with an ERROR within 1 s and nothing is published."""
    platform = load_platform()
    off = pose_msg(platform, scale=1.001)
    assert msg_to_pose(off.pose) is not None          # silently normalised before
    node = InverseKinematicsNode(context=ros_context)
    probe = Probe(ros_context)
    spin = Spinner(ros_context, [node, probe])
    bad = [('stamp', pose_msg(platform, stamp_ns=0)),
           ('base frame', pose_msg(platform, frame='camera_a_optical_frame')),
           ('not unit', pose_msg(platform, scale=1.001)),
           ('not unit', pose_msg(platform, scale=1.0 + 3e-6)),
           ('not unit', pose_msg(platform, scale=0.0))]
    try:
        good = pose_msg(platform)
        spin.wait_for(lambda: probe.pose_pub.get_subscription_count() > 0, 5.0)
        probe.pose_pub.publish(good)
        assert spin.wait_for(lambda: probe.legs, 5.0)
        truth = inverse_kinematics(platform, msg_to_pose(good.pose)).extensions_m[0]
        assert np.allclose(probe.legs[-1][1].position, truth, atol=1e-12)
        for i, (why, msg) in enumerate(bad):
            n = len(probe.legs)
            t0 = time.monotonic()
            deadline = t0 + DETECT_S
            while time.monotonic() < deadline and not probe.first_level(
                    'inverse_kinematics', ERROR, t0):
                probe.pose_pub.publish(msg)
                time.sleep(0.1)
            dt = probe.first_level('inverse_kinematics', ERROR, t0)
            assert dt is not None and dt <= DETECT_S, why
            assert why in probe.status('inverse_kinematics').message
            time.sleep(0.2)
            assert len(probe.legs) == n, f'{why}: legs published'
        good.header.stamp = ns_to_stamp(2_000_000_000)
        n = len(probe.legs)
        probe.pose_pub.publish(good)                                 # recovery
        assert spin.wait_for(lambda: len(probe.legs) > n, 3.0)
        assert stamp_to_ns(probe.legs[-1][1].header.stamp) == 2_000_000_000
        assert list(probe.legs[-1][1].name) == list(LEG_NAMES)
    finally:
        spin.stop()


# --- 5. start-up and shutdown -----------------------------------------------------------------
def run_module(module, *ros_args, timeout=60):
    return subprocess.run([sys.executable, '-m', f'stewart_vision.ros.{module}', '--ros-args',
                           *ros_args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


@pytest.mark.parametrize('module,args,expect', [
    ('marker_detector', ['-p', 'cameras:=[]'], 'at least one camera'),
    ('camera', ['-p', 'camera_name:=camera_z'], 'camera_z'),
    ('camera', ['-p', 'trigger:=free_running'], 'parameter trigger is now mujoco.trigger'),
    ('inverse_kinematics', ['--params-file', '/nonexistent/params.yaml'], 'cannot read'),
    ('inverse_kinematics', ['--params-file', 'MALFORMED'], 'not YAML'),
    ('inverse_kinematics', ['--params-file', 'EMPTY'], 'is empty'),
    ('inverse_kinematics', ['-p', 'platform_file:=NEGATIVE'], 'lower_joint_radius_m'),
])
def test_bad_start_up_input_is_one_line_and_exit_2(tmp_path, module, args, expect):
    """Before: tracebacks for cameras:=[] (TypeError), a malformed or missing params file
    (RCLError), an empty params file silently applied nothing (it is refused now), negative
    joint radii were accepted."""
    files = {'MALFORMED': 'a: [\n', 'EMPTY': ''}
    doc = read_yaml_mapping(os.path.join(ROOT, 'stewart_vision', 'data', 'platform.yaml'), 'p')
    doc['platform']['lower_joint_radius_m'] = -0.25
    with pytest.raises(ValueError, match='lower_joint_radius_m'):
        platform_from_dict(doc)
    import yaml
    files['NEGATIVE'] = yaml.safe_dump(doc)
    resolved = []
    for a in args:
        for key, text in files.items():
            if a.endswith(key):
                path = tmp_path / f'{key.lower()}.yaml'
                path.write_text(text)
                a = a.replace(key, str(path))
        resolved.append(a)
    proc = run_module(module, *resolved)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err[-800:])
    assert 'Traceback' not in err + proc.stdout
    assert expect in err
    assert len([ln for ln in err.splitlines() if ln.startswith('[ERROR]')]) == 1


def test_signals_stop_a_standalone_node_with_0_and_no_traceback():
    """Before: Ctrl-C exited 1 with an RCLError traceback in 24 of 121 stops (a timer
    publishing while the context went away). 20 stops, alternating SIGINT and SIGTERM, at
    different moments after the node is up."""
    failures = []
    for i in range(20):
        proc = subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.sim', '--ros-args',
                                 '-p', 'tick_rate_hz:=500.0'], cwd=ROOT, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        out = []
        for line in proc.stdout:
            out.append(line)
            if 'sim in' in line:
                break
        time.sleep(0.05 * (i % 7))
        proc.send_signal(signal.SIGINT if i % 2 == 0 else signal.SIGTERM)
        rest, _ = proc.communicate(timeout=30)
        text = ''.join(out) + rest
        if proc.returncode != 0 or 'Traceback' in text or 'RCLError' in text:
            failures.append((i, proc.returncode, text[-600:]))
    assert failures == []


def test_pipeline_stops_on_sigint_without_tracebacks():
    """Before: pipeline printed seven ExternalShutdownException tracebacks (one per executor
    thread) on Ctrl-C."""
    proc = subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.pipeline', '--ros-args',
                             '-p', 'width:=160', '-p', 'height:=120'], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = []
    for line in proc.stdout:
        out.append(line)
        if 'legs' in line or len(out) > 40:
            break
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=60)
    text = ''.join(out) + rest
    assert proc.returncode == 0, text[-1500:]
    assert 'Traceback' not in text and 'ExternalShutdownException' not in text, text[-1500:]


def test_a_node_that_dies_inside_pipeline_makes_it_exit_with_an_error(ros_context):
    """Before: a node whose callback raised (the detector, on a bad parameter) died on its
    executor thread and pipeline then exited with status 0. Its thread now records the error,
    which makes pipeline's exit code 1."""
    from stewart_vision.ros.spinning import NodeThreads     # what pipeline spins its nodes on
    node = Node('dies', context=ros_context)
    node.create_timer(0.05, lambda: 1 / 0)
    spin = NodeThreads([node], ros_context)
    try:
        assert spin.wait_for(lambda: not spin.alive(), 5.0)   # the exception ended its spin
    finally:
        spin.stop()
    errors = spin.errors
    assert len(errors) == 1 and 'ZeroDivisionError' in errors[0]


# --- 6. images between processes ---------------------------------------------------------------
def test_640x480_frames_arrive_between_processes_with_the_shipped_profile():
    """The fault: with the stock Fast DDS settings a 640x480 rgb8 frame (900 KiB) is larger
    than the 512 KiB shared-memory segment and most frames are lost between two processes;
    with the shipped profile (config/fastdds_profile.xml) >= 95 % arrive."""
    from stewart_vision.ros.transport import delivery
    stock = delivery(640, 480, frames=30, rate_hz=30.0, profile=False)
    shipped = delivery(640, 480, frames=30, rate_hz=30.0, profile=True)
    assert stock < 0.95 * 30, f'stock settings delivered {stock}/30: the fault did not show'
    assert shipped >= 0.95 * 30, f'{shipped}/30 with the shipped profile'


def test_the_profile_is_applied_only_when_the_user_has_none(tmp_path):
    from stewart_vision.ros.transport import PROFILE_ENV, apply_transport_profile, profile_path
    env = {}
    assert apply_transport_profile(env) == profile_path() == env[PROFILE_ENV]
    assert profile_path().endswith(os.path.join('config', 'fastdds_profile.xml'))
    mine = str(tmp_path / 'mine.xml')
    env = {PROFILE_ENV: mine}
    assert apply_transport_profile(env) == mine and env[PROFILE_ENV] == mine
    env = {'FASTDDS_DEFAULT_PROFILES_FILE': mine}
    assert apply_transport_profile(env) == mine and PROFILE_ENV not in env


# --- 7. a second platform -----------------------------------------------------------------------
def test_two_sims_on_the_global_clock_step_each_other_back(ros_context):
    """The fault behind the starving second platform: two sims in two namespaces both publish
    the global /clock, so a sim-time node sees it jump back many times a second. (The fix,
    -r /clock:=<ns>/clock with a remapped namespace, is tested end to end below.)"""
    sims = [SimNode(context=ros_context, namespace='/stewart'),
            SimNode(context=ros_context, namespace='/stewart_2', parameter_overrides=[
                Parameter('start_time_s', value=100.0)])]
    probe = Node('clock_probe', context=ros_context)
    stamps = []
    probe.create_subscription(Clock, '/clock', lambda m: stamps.append(stamp_to_ns(m.clock)),
                              10)
    spin = Spinner(ros_context, [*sims, probe])
    try:
        spin.wait_for(lambda: len(stamps) > 100, 10.0)
    finally:
        spin.stop()
    backward = sum(1 for a, b in zip(stamps, stamps[1:]) if b < a)
    assert backward > 5


def test_clock_follows_a_remapped_namespace():
    from stewart_vision.ros.entry import clock_remap_args
    argv = ['pipeline', '--ros-args', '-r', '__ns:=/stewart_2']
    assert clock_remap_args(argv)[-2:] == ['-r', '/clock:=/stewart_2/clock']
    assert clock_remap_args(['pipeline']) == ['pipeline']
    mine = argv + ['-r', '/clock:=/shared_clock']
    assert clock_remap_args(mine) == mine


class TwoPlatformListener(Node):
    def __init__(self, context, namespaces):
        super().__init__('two_platform_listener', context=context)
        self.legs = {ns: [] for ns in namespaces}
        self.truth = {ns: {} for ns in namespaces}
        for ns in namespaces:
            self.create_subscription(JointState, f'{ns}/leg_lengths',
                                     lambda m, n=ns: self.legs[n].append(
                                         (time.monotonic(), m)), RESULT_QOS)
            self.create_subscription(JointState, f'{ns}/ground_truth/leg_lengths',
                                     lambda m, n=ns: self.truth[n].__setitem__(
                                         stamp_to_ns(m.header.stamp), np.array(m.position)),
                                     RESULT_QOS)


# Each platform publishes at least this many leg lengths per second while both run (on this
# shared 2-core machine; 10 Hz frames when the host is quiet).
TWO_PLATFORM_FLOOR_HZ = 1.0
LEG_TOLERANCE_M = 2e-4


def test_two_pipelines_in_two_namespaces_from_one_params_file(ros_context):
    """README recipe: ``pipeline --ros-args -r __ns:=/stewart_2 --params-file
    config/pipeline.yaml``. Before: both sims drove the global /clock and the second platform
    got 0.7-2 legs/s (its /stewart/... keyed params did not apply); with the global clock
    forced back (``-r /clock:=/clock``, which clock_remap_args leaves alone) this test fails
    with 0.5 legs/s for /stewart on this 2-core machine. Each platform now publishes
    its own legs, matching only its own ground truth (the second one holds at home, the first
    one moves, and their sim clocks start 100 s apart, so a crossed stamp cannot match)."""
    params = os.path.join(ROOT, 'config', 'pipeline.yaml')
    common = ['--quiet', '--duration', '40', '--ros-args', '--params-file', params,
              '-p', 'width:=320', '-p', 'height:=240']
    procs = [subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.pipeline', *common],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True),
             subprocess.Popen([sys.executable, '-m', 'stewart_vision.ros.pipeline', *common,
                               '-r', '__ns:=/stewart_2', '-p', 'mode:=hold',
                               '-p', 'start_time_s:=101.0'],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)]
    listener = TwoPlatformListener(ros_context, ('/stewart', '/stewart_2'))
    spin = Spinner(ros_context, [listener])
    try:
        assert spin.wait_for(lambda: all(len(v) >= 3 for v in listener.legs.values()), 90.0), \
            {k: len(v) for k, v in listener.legs.items()}
        counts0 = {k: len(v) for k, v in listener.legs.items()}
        t0 = time.monotonic()
        time.sleep(8.0)
        rates = {k: (len(v) - counts0[k]) / (time.monotonic() - t0)
                 for k, v in listener.legs.items()}
        print(f'legs per second: {rates}')
    finally:
        spin.stop()
        for p in procs:
            p.send_signal(signal.SIGINT)
        errs = [p.communicate(timeout=30)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-800:] for e in errs]
    for ns, other in (('/stewart', '/stewart_2'), ('/stewart_2', '/stewart')):
        assert rates[ns] >= TWO_PLATFORM_FLOOR_HZ, rates
        matched = 0
        for _, msg in listener.legs[ns]:
            stamp = stamp_to_ns(msg.header.stamp)
            assert stamp not in listener.truth[other], f'{ns} legs carry a {other} stamp'
            if stamp in listener.truth[ns]:
                err = np.abs(np.array(msg.position) - listener.truth[ns][stamp]).max()
                assert err < LEG_TOLERANCE_M, (ns, err)
                matched += 1
        assert matched >= 0.9 * len(listener.legs[ns]), (ns, matched, len(listener.legs[ns]))
    home = inverse_kinematics(load_platform(), load_platform().home_pose).extensions_m[0]
    held = np.array([m.position for _, m in listener.legs['/stewart_2']])
    assert np.allclose(held, home, atol=2e-3)


# --- 8. JIT stall -------------------------------------------------------------------------------
JIT_SCRIPT = r'''
import sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from stewart_vision.detection import detector as D
from stewart_vision.detection.synthetic import render_marker
img = render_marker(160, 120, [[58, 42], [103, 38], [107, 83], [62, 87]])
D.warm_up()
bgr = img[..., ::-1].copy()[..., ::-1]            # what a bgr8 message gives: negative stride
padded = np.zeros((img.shape[0], img.shape[1] + 16, 3), np.uint8)[:, :img.shape[1]]
padded[:] = img                                    # a padded-step message
times = []
for im in (bgr, padded):
    t = time.perf_counter()
    ok = D.MarkerTracker(D.DetectorConfig()).detect(im).found
    times.append((time.perf_counter() - t, ok))
if sys.argv[2] == 'unfixed':                       # the old path: kernels see the raw layout
    D._kernel_layout = lambda image: image
    t = time.perf_counter()
    D.detect_marker(padded, D.DetectorConfig())
    times.append((time.perf_counter() - t, True))
print(repr(times))
'''


def test_first_bgr_and_padded_images_do_not_compile():
    """With an empty numba cache, warm_up() compiles the kernels; the first BGR and the first
    padded-step image are then detected in well under a second (before: 5-14 s of
    compilation each). The same script with the layout conversion bypassed shows the stall."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        proc = subprocess.run([sys.executable, '-c', JIT_SCRIPT, ROOT, 'unfixed'], env=env,
                              capture_output=True, text=True, timeout=600,
                              cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-1500:]
    times = eval(proc.stdout.strip().splitlines()[-1])
    (t_bgr, ok_bgr), (t_pad, ok_pad), (t_unfixed, _) = times
    assert ok_bgr and ok_pad
    assert t_bgr < 0.5 and t_pad < 0.5, times
    assert t_unfixed > 1.0, f'the stall did not show on the unfixed path: {times}'


def test_the_estimator_refuses_a_bad_camera_info_and_says_so(ros_context):
    """The estimator takes a camera_info only when camera_info_problem accepts it: a NaN in D
    is refused (WARN on its sync status), the last good one stays in use."""
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    node = PoseEstimatorNode(context=ros_context)
    try:
        cam = camera('camera_a')
        good = camera_info_msg(cam, Header())
        node._on_info('camera_a', good)
        assert node.infos['camera_a'] is good
        bad = camera_info_msg(cam, Header())
        bad.d = [float('nan'), 0.0, 0.0, 0.0, 0.0]
        node._on_info('camera_a', bad)
        assert node.infos['camera_a'] is good
        status = node._sync_status(time.monotonic())
        assert status.values['camera_info_refused'] == 1
        # No markers have come yet, so the status is ERROR for the silent cameras; the refusal
        # shows once they report.
        node.sync.stats.last_seen_ns.update({c: node.get_clock().now().nanoseconds
                                             for c in node.cameras})
        status = node._sync_status(time.monotonic())
        assert 'camera_info of camera_a refused' in status.message, status.message
    finally:
        node.destroy_node()
