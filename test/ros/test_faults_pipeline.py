"""Faults of whole processes (issue 10): bad start-up input, signals, a node dying inside
pipeline, and a second platform beside the first.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from repo_paths import ROOT
from ros_helpers import Spinner, exit_report
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import load_platform, platform_from_dict
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.sim import SimNode
from stewart_vision.yaml_files import read_yaml_mapping


# --- start-up and shutdown -----------------------------------------------------------------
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
            failures.append((i, proc.returncode, exit_report(text, 600)))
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
    assert proc.returncode == 0, exit_report(text)
    assert 'Traceback' not in text and 'ExternalShutdownException' not in text, exit_report(text)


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


# --- a second platform -----------------------------------------------------------------------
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
    assert all(p.returncode == 0 for p in procs), [exit_report(e) for e in errs]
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
