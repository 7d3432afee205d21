"""Faults at the marker detector (issue 10): bad parameters at run time, bad camera_info,
cameras that stop, bad images, and the numba compile stall of the first BGR or padded image.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Header

from fault_probe import (DETECT_S, ERROR, Feeder, H, OK, Probe, W, WARN, camera, marker_image,
                         wait_level)
from repo_paths import ROOT
from ros_helpers import Spinner
from stewart_vision.camera.model import CameraModel, camera_info_problem
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.ros.conversions import camera_info_msg, image_to_msg, ns_to_stamp
from stewart_vision.ros.marker_detector import MarkerDetectorNode


def detector(ctx, cameras=('camera_a',), **extra):
    params = [Parameter('cameras', value=list(cameras))]
    params += [Parameter(k, value=v) for k, v in extra.items()]
    return MarkerDetectorNode(context=ctx, parameter_overrides=params)


# --- a runtime parameter change must not kill the detector ---------------------------------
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


# --- camera_info with NaN or huge distortion --------------------------------------------------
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


# --- diagnostics that tell the truth ---------------------------------------------------------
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


# --- JIT stall -------------------------------------------------------------------------------
JIT_SCRIPT = r'''
import sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from stewart_vision.detection import detector as D
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.tracker import MarkerTracker
from stewart_vision.detection.synthetic import render_marker
img = render_marker(160, 120, [[58, 42], [103, 38], [107, 83], [62, 87]])
D.warm_up()
bgr = img[..., ::-1].copy()[..., ::-1]            # what a bgr8 message gives: negative stride
padded = np.zeros((img.shape[0], img.shape[1] + 16, 3), np.uint8)[:, :img.shape[1]]
padded[:] = img                                    # a padded-step message
times = []
for im in (bgr, padded):
    t = time.perf_counter()
    ok = MarkerTracker(DetectorConfig()).detect(im).found
    times.append((time.perf_counter() - t, ok))
if sys.argv[2] == 'unfixed':                       # the old path: kernels see the raw layout
    D.kernel_layout = lambda image: image
    t = time.perf_counter()
    D.detect_marker(padded, DetectorConfig())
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
