"""Simulated webcams through the ROS graph: MJPEG cameras and rolling shutters, the pipeline in
another process, leg lengths against the simulator's truth (the formats themselves:
test/unit/sim/test_webcam_formats.py)."""

import numpy as np

from pipeline_run import LEG_RMS_TOLERANCE_M, LEG_TOLERANCE_M, leg_errors, run_pipeline


def test_mjpeg_sim_cameras_through_pipeline_give_leg_lengths_within_the_tolerance(
        ros_context, tmp_path):
    observer, t0 = run_pipeline(ros_context, tmp_path, {'/**': {'ros__parameters': {
        'width': 320, 'height': 240, 'mujoco': {'encoding': 'mjpeg', 'jpeg_quality': 80}}}},
        run_s=8.0)
    errors = leg_errors(observer, t0, t0 + 8.0)
    assert len(errors) >= 20, len(errors)
    assert max(errors) < LEG_TOLERANCE_M, max(errors)
    assert np.sqrt(np.mean(np.square(errors))) < LEG_RMS_TOLERANCE_M / 2, errors


def test_rolling_shutter_sim_cameras_through_pipeline_give_leg_lengths_within_the_tolerance(
        ros_context, tmp_path):
    """Free-running 10 Hz cameras with a 25 ms rolling shutter (sim time at 0.2x wall time,
    so that the renders of every row keep up on a loaded machine: a late capture is dropped),
    the estimator told each camera's readout."""
    readout = 0.025
    observer, t0 = run_pipeline(ros_context, tmp_path, {
        '/**': {'ros__parameters': {
            'width': 320, 'height': 240, 'rate_hz': 10.0, 'real_time_factor': 0.2,
            'mujoco': {'trigger': 'free_running', 'readout_s': readout},
            'readout_s': [readout] * 3}},
        '/**/camera_b': {'ros__parameters': {'mujoco': {'phase_s': 0.031}}},
        '/**/camera_c': {'ros__parameters': {'mujoco': {'phase_s': 0.067}}}}, run_s=15.0)
    errors = leg_errors(observer, t0, t0 + 15.0)
    assert len(errors) >= 8, len(errors)
    assert max(errors) < LEG_TOLERANCE_M, max(errors)
    assert np.sqrt(np.mean(np.square(errors))) < LEG_RMS_TOLERANCE_M, errors
