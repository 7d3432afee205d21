"""The sim in lockstep with its cameras (``lockstep``, on in ``pipeline``): every frame trigger
answered by every camera, sim time as fast as the renders allow, and a camera that stops
answering never stops the sim (small images, loopback, the test run's own domain)."""

import re
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, JointState

from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.monitoring.status import OK, WARN
from stewart_vision.monitoring.live_status import LiveStatus
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.qos import SENSOR_QOS
from stewart_vision.ros.sim import Lockstep

CAMERAS = ('camera_a', 'camera_b', 'camera_c')
SMALL = [Parameter('width', value=320), Parameter('height', value=240)]
PERIOD_NS = 100_000_000                 # the sim's 10 Hz frame trigger
RTF = re.compile(r'real time x(\d+\.\d+)')


# --- the bookkeeping, without ROS -------------------------------------------------------------
def test_lockstep_waits_for_every_camera_then_goes_on():
    ls = Lockstep(CAMERAS, timeout_s=1.0)
    assert not ls.hold(0.0)                      # before the first trigger: nothing to wait for
    ls.trigger(1 * PERIOD_NS, 0.0)
    assert ls.hold(0.05)
    ls.answer('camera_a', PERIOD_NS, 0.06)
    ls.answer('camera_b', PERIOD_NS, 0.07)
    assert ls.hold(0.08)
    ls.answer('camera_c', PERIOD_NS, 0.09)
    assert not ls.hold(0.10)
    assert ls.status(0.1).level == OK and ls.waits == 1


def test_a_silent_camera_is_named_and_not_waited_for_until_it_answers_again():
    ls = Lockstep(CAMERAS, timeout_s=1.0)
    ls.trigger(PERIOD_NS, 0.0)
    ls.answer('camera_a', PERIOD_NS, 0.05)
    ls.answer('camera_b', PERIOD_NS, 0.05)
    assert ls.hold(0.9)
    assert not ls.hold(1.01)                     # the timeout: go on without camera_c
    status = ls.status(1.01)
    assert status.level == WARN and 'camera_c' in status.message
    assert 'camera_a' not in status.message
    ls.trigger(2 * PERIOD_NS, 1.1)
    ls.answer('camera_a', 2 * PERIOD_NS, 1.15)
    ls.answer('camera_b', 2 * PERIOD_NS, 1.15)
    assert not ls.hold(1.16)                     # camera_c is not waited for any more
    ls.answer('camera_c', 2 * PERIOD_NS, 1.2)    # it answers a trigger: waited for again
    assert ls.status(1.2).level == OK
    ls.trigger(3 * PERIOD_NS, 1.3)
    ls.answer('camera_a', 3 * PERIOD_NS, 1.35)
    ls.answer('camera_b', 3 * PERIOD_NS, 1.35)
    assert ls.hold(1.36)


def test_free_running_cameras_and_no_cameras_are_never_waited_for():
    ls = Lockstep(CAMERAS, timeout_s=1.0)
    ls.trigger(PERIOD_NS, 0.0)
    for cam in CAMERAS:
        ls.answer(cam, PERIOD_NS + 11_000_000, 0.02)     # a stamp that is no trigger's
    assert not ls.hold(0.03)
    ls.trigger(2 * PERIOD_NS, 0.1)
    assert not ls.hold(0.11)
    assert ls.status(0.11).level == OK and 'free-running' in ls.status(0.11).message
    none = Lockstep((), timeout_s=1.0)
    none.trigger(PERIOD_NS, 0.0)
    assert not none.hold(0.01)


def test_status_line_counts_frames_in_sim_time_and_says_the_real_time_factor():
    status = LiveStatus(CAMERAS, sim_time=True)
    # 40 frame sets at 10 Hz of sim time, delivered at half real time (one per 0.2 s wall).
    for k in range(40):
        wall = 0.2 * k
        for cam in CAMERAS:
            status.on_frame(cam, (k + 10) * PERIOD_NS, wall)
        status.on_clock(1.0 + 0.1 * k, wall)
    line = status.line(0.2 * 39)
    assert line.startswith('fps (sim time) a:10.0 b:10.0 c:10.0 | real time x0.50 |'), line
    assert 'latency image->legs' in line
    assert 4.5 <= status.fps('camera_a', 0.2 * 39) <= 5.5     # per wall second, as before


# --- through the ROS graph --------------------------------------------------------------------
class Observer(Node):
    """Frame triggers, camera_info stamps, leg-length stamps and the sim's diagnostics."""

    def __init__(self, context):
        super().__init__('lockstep_observer', context=context)
        self.triggers, self.legs, self.sim_status = [], [], []
        self.frames = {c: [] for c in CAMERAS}
        self.create_subscription(PoseStamped, '/stewart/ground_truth/pose',
                                 lambda m: self.triggers.append(stamp_to_ns(m.header.stamp)),
                                 50)
        self.create_subscription(JointState, '/stewart/leg_lengths',
                                 lambda m: self.legs.append(stamp_to_ns(m.header.stamp)), 50)
        for cam in CAMERAS:
            self.create_subscription(
                CameraInfo, f'/stewart/{cam}/camera_info',
                lambda m, c=cam: self.frames[c].append(stamp_to_ns(m.header.stamp)),
                SENSOR_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 50)

    def _diagnostics(self, msg):
        self.sim_status += [(time.monotonic(), s) for s in msg.status
                            if s.name == 'sim: simulation']


def test_pipeline_in_lockstep_answers_every_trigger_and_gives_legs_for_every_set(ros_context):
    observer = Observer(ros_context)
    spin = Spinner(ros_context, [observer])
    proc = subprocess.Popen(
        [sys.executable, '-m', 'stewart_vision.ros.pipeline', '--duration', '120',
         '--ros-args', '-p', 'width:=320', '-p', 'height:=240', '--log-level', 'warn'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        started = spin.wait_for(lambda: len(observer.legs) >= 3, 90.0)
        if started:
            first_legs = observer.legs[0]
            # 6 s of sim time after the first leg lengths, whatever the wall time it takes.
            spin.wait_for(lambda: observer.triggers and
                          observer.triggers[-1] > first_legs + 7 * 10**9, 60.0)
            spin.wait_for(lambda: False, 1.0)         # the last sets are still on the way
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=30)
        spin.stop()
    assert started, f'no leg lengths; pipeline stderr:\n{err[-2000:]}'
    # The span: 1 s of sim time after the first leg lengths to 0.5 s before the last trigger.
    lo, hi = first_legs + 10**9, observer.triggers[-1] - 5 * 10**8
    triggers = sorted(s for s in set(observer.triggers) if lo <= s <= hi)
    span_s = (triggers[-1] - triggers[0]) * 1e-9
    assert span_s >= 5.0, (span_s, len(triggers))
    assert set(range(triggers[0], triggers[-1] + 1, PERIOD_NS)) == set(triggers), \
        'the sim skipped a frame trigger'
    for cam in CAMERAS:
        frames = sorted(s for s in set(observer.frames[cam]) if lo <= s <= hi)
        missing = sorted(set(triggers) - set(frames))
        assert not missing, f'{cam} did not answer {len(missing)} of {len(triggers)} triggers'
        fps = (len(frames) - 1) / span_s
        assert abs(fps - 10.0) < 1e-6, (cam, fps)
    legs = set(observer.legs)
    without = [s for s in triggers if s not in legs]
    assert not without, f'{len(without)} of {len(triggers)} frame sets gave no leg lengths'
    # The real-time factor, on the status line and in the sim's diagnostics.
    factors = [float(v) for v in RTF.findall(out)]
    assert factors and 0.05 < factors[-1] < 1.2, out[-1500:]
    status = observer.sim_status[-1][1]
    values = {v.key: v.value for v in status.values}
    assert values['lockstep'] == 'on' and 0.05 < float(values['real_time_factor']) < 1.2, values
    assert values['lockstep_not_answering'] == '-', (status.message, values)


def test_a_stopped_camera_makes_the_sim_go_on_after_the_timeout_and_is_named(ros_context):
    from types import SimpleNamespace
    from stewart_vision.ros.pipeline import build_nodes
    opts = SimpleNamespace(no_sim=False, closed_loop=False, quiet=True)
    nodes = build_nodes(opts, context=ros_context, overrides=SMALL)
    sim = nodes[0]
    observer = Observer(ros_context)
    spin = Spinner(ros_context, [*nodes, observer])
    try:
        assert spin.wait_for(lambda: len(observer.legs) >= 10, 90.0), 'no leg lengths'
        assert sim.lockstep is not None and not sim.lockstep.lost, sim.lockstep.lost
        waits = sim.lockstep.waits
        index = next(i for i, n in enumerate(spin.nodes) if n.get_name() == 'camera_c')
        assert spin.stop_node(index)
        stopped, at_stop = time.monotonic(), observer.triggers[-1]
        # Before the timeout the sim waits for camera_c (one trigger it may have answered
        # as it stopped, one more in flight to the observer).
        spin.wait_for(lambda: False, 0.6)
        assert observer.triggers[-1] <= at_stop + 2 * PERIOD_NS, \
            (observer.triggers[-1] - at_stop) / PERIOD_NS
        # Within the 1 s timeout (and a report) the sim names camera_c and goes on.
        assert spin.wait_for(lambda: any(
            t > stopped and s.level == bytes([WARN]) and 'camera_c' in s.message
            for t, s in observer.sim_status), 5.0), [s.message for _, s in observer.sim_status]
        assert spin.wait_for(lambda: observer.triggers[-1] > at_stop + 10 * PERIOD_NS, 10.0), \
            'the sim stopped with camera_c'
        assert 'camera_a' not in observer.sim_status[-1][1].message
        # camera_c answers again: waited for again, the WARN is gone.
        spin.start_node(index)
        back = time.monotonic()
        assert spin.wait_for(lambda: any(t > back + 0.5 and s.level == bytes([OK])
                                         for t, s in observer.sim_status), 30.0), \
            [s.message for _, s in observer.sim_status[-3:]]
        assert not sim.lockstep.lost and sim.lockstep.waits > waits
    finally:
        spin.stop()
