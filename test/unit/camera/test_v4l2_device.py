"""A V4L2 camera as a driver (stewart_vision.camera.v4l2_device through V4l2Source), against a
fake capture device: pixel format and controls set and read back, a missing or clamped
control a warning naming it, auto exposure / autofocus a warning, MJPEG passed through, only
the newest frame delivered, a lost device reopened by itself with its controls."""

import time

import cv2
import numpy as np
import pytest

from fake_v4l2 import MJPG, YUYV, FakeDevice, frame_number
from stewart_vision.camera.sources import CameraSourceError, V4l2Source
from stewart_vision.camera.v4l2_device import decode_frame, fourcc_text

MANUAL = {'exposure_auto': 'manual', 'exposure_time_us': 10000, 'focus_auto': 'manual',
          'focus_absolute': 30, 'white_balance_auto': 'manual',
          'white_balance_temperature': 5000, 'gain': 12}


def source_on(device, **kwargs):
    return V4l2Source('/dev/fake', device.width, device.height, device.fps,
                      open_capture=device.open, **kwargs)


def wait_for(predicate, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_controls_are_set_in_device_units_read_back_and_reported():
    device = FakeDevice()
    source = source_on(device, controls=MANUAL)
    cap = device.captures[-1]
    assert cap.controls[cv2.CAP_PROP_AUTO_EXPOSURE] == 1          # V4L2 menu: 1 manual
    assert cap.controls[cv2.CAP_PROP_EXPOSURE] == 100             # 10 ms in 100 us steps
    assert cap.controls[cv2.CAP_PROP_AUTOFOCUS] == 0
    assert cap.controls[cv2.CAP_PROP_FOCUS] == 30
    assert cap.controls[cv2.CAP_PROP_WB_TEMPERATURE] == 5000
    assert cap.controls[cv2.CAP_PROP_GAIN] == 12
    # The auto modes before the values they govern (a driver refuses those while auto).
    props = [p for p, _ in cap.sets]
    assert props.index(cv2.CAP_PROP_AUTO_EXPOSURE) < props.index(cv2.CAP_PROP_EXPOSURE)
    assert (cv2.CAP_PROP_BUFFERSIZE, 1) in cap.sets
    report = source.report
    assert report.warnings == ()
    values = report.values()
    assert values['exposure_auto'] == 'manual (1)' and values['exposure_time_us'] == '10000'
    assert values['focus_auto'] == 'manual (0)' and values['gain'] == '12'
    assert values['buffer_size'] == 1 and values['device_size'] == '160x120'
    source.close()


def test_keep_leaves_a_control_alone_and_still_reports_it():
    device = FakeDevice()
    source = source_on(device, controls={'exposure_auto': 'manual', 'focus_auto': 'manual'})
    cap = device.captures[-1]
    touched = {p for p, _ in cap.sets}
    assert cv2.CAP_PROP_GAIN not in touched and cv2.CAP_PROP_EXPOSURE not in touched
    assert source.report.values()['exposure_time_us'] == '15600'    # the device's 156 steps
    assert source.report.warnings == ()
    source.close()


def test_a_control_the_device_lacks_or_clamps_is_a_warning_naming_it_not_a_crash():
    device = FakeDevice(controls={cv2.CAP_PROP_AUTO_EXPOSURE: 1, cv2.CAP_PROP_EXPOSURE: 100,
                                  cv2.CAP_PROP_GAIN: 0},
                        clamp={cv2.CAP_PROP_GAIN: (0, 100)})
    source = source_on(device, controls={**MANUAL, 'gain': 300})
    warnings = source.report.warnings
    assert any(w.startswith('v4l2.focus_absolute: the device has no such control') and
               'CAP_PROP_FOCUS' in w for w in warnings), warnings
    assert any(w.startswith('v4l2.white_balance_temperature: the device has no') for w in
               warnings)
    assert 'v4l2.gain: 300 asked, the device reads 100' in warnings
    assert not any('exposure' in w for w in warnings)
    assert source.report.values()['focus_absolute'] == 'n/a'
    assert source_on(device).next_frame() is not None             # it still captures
    source.close()


@pytest.mark.parametrize('controls,named', [
    ({}, ('exposure_auto is auto', 'focus_auto is auto')),               # the device's own: auto
    ({'exposure_auto': 'auto', 'focus_auto': 'manual'}, ('exposure_auto is auto',)),
    ({'exposure_auto': 'manual', 'focus_auto': 'auto'}, ('focus_auto is auto',))])
def test_auto_exposure_or_autofocus_on_is_a_warning_that_the_calibration_does_not_hold(
        controls, named):
    device = FakeDevice()
    source = source_on(device, controls=controls)
    calibration = [w for w in source.report.warnings if 'calibration does not hold' in w]
    assert [w.split(':')[0] for w in calibration] == list(named)
    if controls.get('exposure_auto') == 'auto':
        assert device.captures[-1].controls[cv2.CAP_PROP_AUTO_EXPOSURE] == 3
    source.close()


def test_pixel_format_is_asked_read_back_and_a_refused_one_is_a_warning():
    device = FakeDevice(formats=(YUYV, MJPG))
    source = source_on(device, pixel_format='mjpeg')
    assert (cv2.CAP_PROP_FOURCC, MJPG) in device.captures[-1].sets
    assert source.report.pixel_format == 'MJPG' and source.report.jpeg_passthrough
    source.close()
    auto = source_on(device)                     # auto: no FOURCC set, the device's choice
    assert cv2.CAP_PROP_FOURCC not in [p for p, _ in device.captures[-1].sets]
    assert auto.report.pixel_format == 'YUYV' and not auto.report.jpeg_passthrough
    auto.close()
    yuyv_only = FakeDevice(formats=(YUYV,))
    refused = source_on(yuyv_only, pixel_format='mjpeg')
    assert 'v4l2.pixel_format: mjpeg (MJPG) asked, the device gives YUYV' in \
        refused.report.warnings
    refused.close()
    with pytest.raises(CameraSourceError, match='pixel_format'):
        source_on(device, pixel_format='h264')
    assert fourcc_text(-1) == 'unknown' and fourcc_text(MJPG) == 'MJPG'


def test_an_mjpeg_stream_passes_the_devices_jpeg_through_and_decodes_it_for_the_image():
    device = FakeDevice(formats=(MJPG,))
    source = source_on(device)
    frame = source.next_frame()
    assert frame.jpeg is not None and frame.jpeg[:2] == b'\xff\xd8'
    assert source.last_jpeg == frame.jpeg
    decoded = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert np.array_equal(frame.image, decoded) and frame.image.shape == (120, 160, 3)
    assert abs(int(frame.image[60, 80, 0]) - 60) <= 2
    source.close()
    with pytest.raises(Exception, match='no JPEG'):
        decode_frame(np.zeros((1, 50), np.uint8))


def test_the_newest_frame_is_delivered_after_a_pause_not_the_buffered_ones():
    device = FakeDevice(fps=50.0, queue=4)
    device.buffer_size_settable = False          # a driver that keeps its four buffers
    source = source_on(device)
    assert source.report.buffer_size is None
    source.start()
    assert wait_for(lambda: source.capture_thread.frames >= 3, 2.0)
    source.next_frame()
    time.sleep(0.5)                              # the node busy: 25 frames captured meanwhile
    frame = source.next_frame()
    newest = device.frame_index(time.monotonic())
    assert newest - frame_number(frame.image) <= 2, (newest, frame_number(frame.image))
    assert wait_for(lambda: source.capture_thread._newest is not None, 1.0)
    assert frame_number(source.next_frame().image) > frame_number(frame.image)   # not twice
    assert source.capture_thread.overwritten >= 10          # ~25 came while it waited
    source.close()


def test_a_lost_device_is_an_error_at_once_and_comes_back_by_itself_with_its_controls():
    device = FakeDevice(fps=50.0)
    messages = []
    source = source_on(device, controls=MANUAL)
    source.start(log=messages.append, retry_first_s=0.1, retry_max_s=0.4)
    assert wait_for(lambda: source.next_frame() is not None, 2.0)
    assert source.health().error is None
    device.unplug()
    lost = time.monotonic()
    assert wait_for(lambda: source.health().error is not None, 1.0)
    assert time.monotonic() - lost < 1.0
    assert source.health().error.startswith('device lost (no frame)')
    time.sleep(0.8)                             # tries at 0.1, 0.3, 0.7 s: all fail
    tries = [c for c in device.captures[1:]]
    assert len(tries) >= 2 and not any(c.isOpened() for c in tries)
    device.replug()
    assert wait_for(lambda: source.health().error is None, 2.0)
    assert wait_for(lambda: source.next_frame() is not None, 1.0)
    back = device.captures[-1]
    assert back.isOpened() and back.controls[cv2.CAP_PROP_EXPOSURE] == 100
    assert back.controls[cv2.CAP_PROP_AUTO_EXPOSURE] == 1 and (cv2.CAP_PROP_BUFFERSIZE, 1) in \
        back.sets
    health = source.health()
    assert health.values['device_losses'] == 1 and health.values['reconnects'] == 1
    assert messages[0].startswith('device lost') and messages[-1].startswith('device back')
    source.close()
    assert back.released


def test_a_device_that_stops_delivering_without_failing_is_an_error_too():
    device = FakeDevice(fps=50.0)
    source = source_on(device)
    source.start(silent_s=0.2)
    assert wait_for(lambda: source.health().error is None and source.next_frame(), 2.0)
    device.stalled = True                       # read() hangs, as on a wedged device
    assert wait_for(lambda: source.health().error is not None, 1.0)
    assert 'no frame for' in source.health().error
    device.stalled = False
    assert wait_for(lambda: source.health().error is None, 1.0)
    source.close()
