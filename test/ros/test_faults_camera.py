"""Faults at the camera (issue 10): a camera whose sim stops says so.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import time

from rclpy.parameter import Parameter

from fault_probe import DETECT_S, ERROR, H, OK, Probe, W, WARN, wait_level
from ros_helpers import Spinner
from stewart_vision.ros.sim import SimNode


# --- diagnostics that tell the truth -------------------------------------------------------------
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
