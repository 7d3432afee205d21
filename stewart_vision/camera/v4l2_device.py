"""A V4L2 camera as a driver, not a file: its pixel format and controls, set through OpenCV and
read back; a capture thread that keeps only the newest frame and reopens a lost device with
back-off (no rclpy: the camera node's ``v4l2`` backend drives
:class:`~stewart_vision.camera.sources.V4l2Source`, which uses this).

What OpenCV's CAP_V4L2 backend does with each property (modules/videoio/src/cap_v4l.cpp):

* ``CAP_PROP_FOURCC`` sets the pixel format (VIDIOC_S_FMT; the driver may give another, so it
  is read back); ``CAP_PROP_BUFFERSIZE`` the number of driver buffers (1..10).
* The controls map onto V4L2 controls in the device's own units (OpenCV 4 does not normalise
  them unless ``OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED`` is set): ``CAP_PROP_AUTO_EXPOSURE`` is
  the ``exposure_auto`` menu (1 manual, 3 aperture priority), ``CAP_PROP_EXPOSURE``
  ``exposure_absolute`` in 100 us steps, ``CAP_PROP_AUTOFOCUS``/``CAP_PROP_FOCUS``,
  ``CAP_PROP_AUTO_WB``/``CAP_PROP_WB_TEMPERATURE`` (K) and ``CAP_PROP_GAIN``. A control the
  device lacks: ``set`` returns False and ``get`` -1.
* ``CAP_PROP_CONVERT_RGB`` 0 on an MJPEG stream makes ``read()`` return the driver's buffer
  unchanged: a (1, N) uint8 array, the frame's JPEG bytes (N = bytesused). Those are what
  :func:`decode_frame` returns as ``jpeg`` (and decodes for the RGB image), so a compressed
  image can be published without re-encoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import threading
import time

import numpy as np

PIXEL_FORMATS = {'auto': None, 'mjpeg': 'MJPG', 'yuyv': 'YUYV'}
# auto | manual, not on | off: YAML (a params file, -p x:=off) reads those as booleans
SWITCH = ('keep', 'auto', 'manual')
KEEP_VALUE = -1
RETRY_FIRST_S, RETRY_MAX_S = 0.5, 5.0


@dataclass(frozen=True)
class Control:
    """One camera control, parameter ``v4l2.<name>``: a switch (keep | auto | manual) or a value
    (an int; -1 keeps the device's), set as ``prop`` in device units (``scale`` device units
    per parameter unit)."""
    name: str
    prop: str
    description: str
    switch: bool = False
    on: int = 1
    off: int = 0
    scale: float = 1.0
    unit: str = ''
    invalidates_calibration: str = ''     # why it must be off for a calibrated camera

    @property
    def keep(self):
        return 'keep' if self.switch else KEEP_VALUE

    def device_value(self, value) -> float:
        if self.switch:
            return float(self.on if value == 'auto' else self.off)
        return float(value) * self.scale

    def shown(self, device) -> str:
        """The read-back value as the parameter would give it."""
        if device is None:
            return 'n/a'
        if self.switch:
            return f'{"manual" if round(device) == self.off else "auto"} ({device:g})'
        return f'{device / self.scale:g}'


# Auto modes before the values they govern (a driver refuses an exposure time while auto).
CONTROLS = (
    Control('exposure_auto', 'CAP_PROP_AUTO_EXPOSURE', 'Exposure mode (V4L2 exposure_auto: '
            'manual = 1, auto = 3 aperture priority); keep: the device\'s', switch=True,
            on=3, off=1, invalidates_calibration='the brightness, and so the edges the '
            'detector fits, change from frame to frame'),
    Control('exposure_time_us', 'CAP_PROP_EXPOSURE', 'Exposure time (V4L2 exposure_absolute, '
            'in 100 us steps; needs exposure_auto manual); -1: keep', scale=0.01, unit='us'),
    Control('focus_auto', 'CAP_PROP_AUTOFOCUS', 'Focus mode (autofocus); keep: the device\'s',
            switch=True,
            invalidates_calibration='the focal length and distortion move with the focus'),
    Control('focus_absolute', 'CAP_PROP_FOCUS', 'Focus position (device units; needs '
            'focus_auto manual); -1: keep'),
    Control('white_balance_auto', 'CAP_PROP_AUTO_WB', 'White balance mode; keep: the '
            'device\'s', switch=True),
    Control('white_balance_temperature', 'CAP_PROP_WB_TEMPERATURE', 'White balance '
            'temperature (needs white_balance_auto manual); -1: keep', unit='K'),
    Control('gain', 'CAP_PROP_GAIN', 'Gain (device units); -1: keep'),
)
CONTROL_NAMES = tuple(c.name for c in CONTROLS)


def fourcc_code(text: str) -> int:
    return int.from_bytes(text.encode('ascii'), 'little')


def fourcc_text(value) -> str:
    """'MJPG' for the FOURCC OpenCV reads back as a float; 'unknown' for 0 / -1."""
    try:
        code = int(value)
    except (TypeError, ValueError, OverflowError):
        return 'unknown'
    if code <= 0:
        return 'unknown'
    text = code.to_bytes(4, 'little', signed=False).decode('ascii', 'replace')
    return text if text.isprintable() else 'unknown'


@dataclass(frozen=True)
class ControlState:
    """A control after it was applied: what was asked (the parameter's value), what the
    device reads back (device units; None: it has no such control) and what is wrong."""
    control: Control
    wanted: object
    device: float | None
    problem: str | None = None

    @property
    def auto_on(self) -> bool:
        c = self.control
        return c.switch and self.device is not None and round(self.device) != c.off


@dataclass(frozen=True)
class DeviceReport:
    """What the device was configured to and what it reads back."""
    pixel_format: str                       # read back, e.g. 'MJPG'
    width: int
    height: int
    fps: float
    buffer_size: int | None
    jpeg_passthrough: bool                  # read() gives the JPEG bytes (MJPEG, CONVERT_RGB 0)
    controls: tuple[ControlState, ...] = ()
    warnings: tuple[str, ...] = ()

    def values(self) -> dict:
        out = {'pixel_format': self.pixel_format, 'device_size': f'{self.width}x{self.height}',
               'device_fps': f'{self.fps:g}',
               'buffer_size': 'n/a' if self.buffer_size is None else self.buffer_size,
               'jpeg_passthrough': self.jpeg_passthrough}
        for s in self.controls:
            out[s.control.name] = s.control.shown(s.device)
        return out


def _read(cap, prop) -> float | None:
    try:
        value = float(cap.get(prop))
    except Exception:   # noqa: BLE001 - a driver's error is a missing control, not a crash
        return None
    return None if value == -1 or not np.isfinite(value) else value


def _set(cap, prop, value) -> bool:
    try:
        return bool(cap.set(prop, value))
    except Exception:   # noqa: BLE001
        return False


def apply_control(cap, control: Control, value) -> ControlState:
    """Set ``control`` to the parameter value ``value`` (unless it is keep) and read it back."""
    import cv2
    prop = getattr(cv2, control.prop)
    param = f'v4l2.{control.name}'
    if value == control.keep:
        return ControlState(control, value, _read(cap, prop))
    wanted = control.device_value(value)
    ok = _set(cap, prop, wanted)
    device = _read(cap, prop)
    problem = None
    if device is None:
        problem = f'{param}: the device has no such control ({control.prop})'
    elif not ok:
        problem = (f'{param}: the device refused {value!r} (reads {control.shown(device)})')
    elif abs(device - wanted) > max(0.5, 1e-6 * abs(wanted)):
        problem = f'{param}: {value!r} asked, the device reads {control.shown(device)}'
    return ControlState(control, value, device, problem)


def configure_capture(cap, width: int, height: int, fps: float, pixel_format: str = 'auto',
                      controls: dict | None = None) -> DeviceReport:
    """Set the pixel format, size, rate, a one-frame buffer and the controls of an open
    capture, in that order (each of the first ones may restart the stream), and read them all
    back; what did not take is a warning naming it."""
    import cv2
    if pixel_format not in PIXEL_FORMATS:
        raise ValueError(f'v4l2.pixel_format {pixel_format!r} is not one of '
                         f'{list(PIXEL_FORMATS)}')
    unknown = set(controls or {}) - set(CONTROL_NAMES)
    if unknown:
        raise ValueError(f'unknown v4l2 controls {sorted(unknown)}')
    warnings = []
    asked = PIXEL_FORMATS[pixel_format]
    if asked:
        _set(cap, cv2.CAP_PROP_FOURCC, fourcc_code(asked))
    _set(cap, cv2.CAP_PROP_FRAME_WIDTH, width)
    _set(cap, cv2.CAP_PROP_FRAME_HEIGHT, height)
    _set(cap, cv2.CAP_PROP_FPS, fps)
    buffer_size = _read(cap, cv2.CAP_PROP_BUFFERSIZE) if _set(
        cap, cv2.CAP_PROP_BUFFERSIZE, 1) else None
    got = fourcc_text(_read(cap, cv2.CAP_PROP_FOURCC))
    if asked and got != asked:
        warnings.append(f'v4l2.pixel_format: {pixel_format} ({asked}) asked, the device gives '
                        f'{got}')
    passthrough = got in ('MJPG', 'JPEG') and _set(cap, cv2.CAP_PROP_CONVERT_RGB, 0)
    states = tuple(apply_control(cap, c, (controls or {}).get(c.name, c.keep))
                   for c in CONTROLS)
    for s in states:
        if s.problem:
            warnings.append(s.problem)
        if s.auto_on and s.control.invalidates_calibration:
            warnings.append(f'{s.control.name} is auto: {s.control.invalidates_calibration}, '
                            f'so the calibration does not hold; set v4l2.{s.control.name}: '
                            'manual')
    read_w, read_h = _read(cap, cv2.CAP_PROP_FRAME_WIDTH), _read(cap, cv2.CAP_PROP_FRAME_HEIGHT)
    read_fps = _read(cap, cv2.CAP_PROP_FPS)
    return DeviceReport(got, int(read_w or 0), int(read_h or 0), float(read_fps or 0.0),
                        None if buffer_size is None else int(buffer_size), bool(passthrough),
                        states, tuple(warnings))


class BadFrame(Exception):
    """A frame the device delivered but that cannot be used (a corrupt JPEG)."""


def decode_frame(raw) -> tuple[np.ndarray, bytes | None]:
    """The RGB image of what ``cap.read()`` returned, and its JPEG bytes when it is the raw
    MJPEG buffer (a (1, N) or (N,) uint8 array); a BGR (H, W, 3) image has none."""
    import cv2
    raw = np.asarray(raw)
    if raw.dtype == np.uint8 and (raw.ndim == 1 or (raw.ndim == 2 and raw.shape[0] == 1)):
        jpeg = raw.tobytes()
        bgr = cv2.imdecode(raw.reshape(-1), cv2.IMREAD_COLOR)
        if bgr is None:
            raise BadFrame(f'a frame of {len(jpeg)} bytes is no JPEG')
        return np.ascontiguousarray(bgr[..., ::-1]), jpeg
    if raw.dtype == np.uint8 and raw.ndim == 3 and raw.shape[2] == 3:
        return cv2.cvtColor(raw, cv2.COLOR_BGR2RGB), None
    raise BadFrame(f'a frame of {raw.dtype} {raw.shape} is neither BGR nor JPEG')


@dataclass
class Health:
    """The capture thread's state, for a diagnostic: ``error`` while the device is lost or
    silent, and counts."""
    error: str | None
    values: dict = field(default_factory=dict)


class NewestFrameThread:
    """Owns the device's reads: a thread reads as fast as the device delivers and keeps only
    the newest frame (an older one not taken yet is overwritten, never queued), so the node
    never blocks on a read, and never gets a stale frame.

    ``read()`` returns a frame, None when the device delivered none (unplugged, stopped) or
    raises :class:`BadFrame`; ``reopen()`` opens and configures the device again (True when
    it is back), ``release()`` lets it go. A lost device is reopened after ``retry_first_s``,
    then at doubling intervals up to ``retry_max_s``, until it is back; ``on_frame()`` is
    called (on this thread) after each new frame, ``log(message)`` on a loss and a return.
    """

    def __init__(self, read, reopen, release, name: str = 'v4l2', on_frame=None, log=None,
                 retry_first_s: float = RETRY_FIRST_S, retry_max_s: float = RETRY_MAX_S,
                 silent_s: float = 0.5, monotonic=time.monotonic):
        self._read, self._reopen, self._release = read, reopen, release
        self.on_frame, self.log = on_frame, log or (lambda message: None)
        self.retry_first_s, self.retry_max_s = retry_first_s, retry_max_s
        self.silent_s = silent_s
        self.monotonic = monotonic
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._newest = None
        self.frames = self.overwritten = self.bad_frames = 0
        self.losses = self.reconnects = self.tries = 0
        self.lost_reason: str | None = None
        self.lost_since: float | None = None
        self.next_try_s: float | None = None
        self.started = self.last_frame_s = monotonic()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def take(self):
        """The newest frame not taken yet, or None."""
        with self._lock:
            frame, self._newest = self._newest, None
        return frame

    def health(self, now: float | None = None) -> Health:
        now = self.monotonic() if now is None else now
        values = {'frames_captured': self.frames, 'frames_overwritten': self.overwritten,
                  'bad_frames': self.bad_frames, 'device_losses': self.losses,
                  'reconnects': self.reconnects,
                  'since_last_capture_s': f'{now - self.last_frame_s:.3f}'}
        if self.lost_since is not None:
            wait = max(0.0, (self.next_try_s or now) - now)
            return Health(f'device lost ({self.lost_reason}) {now - self.lost_since:.1f} s '
                          f'ago: reopening, {self.tries} tries, next in {wait:.1f} s', values)
        if now - self.last_frame_s > self.silent_s:
            return Health(f'the device delivered no frame for {now - self.last_frame_s:.2f} s',
                          values)
        return Health(None, values)

    def stop(self, timeout_s: float = 1.0) -> bool:
        """Stop the thread (it releases the device); False when a read still hangs after
        ``timeout_s`` (the thread releases it when the read returns)."""
        self._stop.set()
        self.thread.join(timeout_s)
        return not self.thread.is_alive()

    def _lost(self, reason: str) -> None:
        now = self.monotonic()
        self.losses += 1
        self.lost_reason, self.lost_since, self.tries = reason, now, 0
        self.next_try_s = now + self.retry_first_s
        self.log(f'device lost ({reason}): reopening in {self.retry_first_s:g} s')
        self._safe(self._release)

    @staticmethod
    def _safe(fn):
        try:
            return fn()
        except Exception:   # noqa: BLE001 - a failing driver call must not end the thread
            return None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self.lost_since is not None:
                    self._retry()
                    continue
                try:
                    frame = self._read()
                except BadFrame:
                    self.bad_frames += 1
                    continue
                except Exception as exc:   # noqa: BLE001 - a driver error is a lost device
                    self._lost(f'read failed: {exc}')
                    continue
                if frame is None:
                    self._lost('no frame')
                    continue
                self.frames += 1
                self.last_frame_s = self.monotonic()
                with self._lock:
                    if self._newest is not None:
                        self.overwritten += 1
                    self._newest = frame
                if self.on_frame is not None:
                    self._safe(self.on_frame)
        finally:
            self._safe(self._release)

    def _retry(self) -> None:
        wait = self.next_try_s - self.monotonic()
        if wait > 0 and self._stop.wait(wait):
            return
        self.tries += 1
        if self._safe(self._reopen):
            down = self.monotonic() - self.lost_since
            self.reconnects += 1
            self.lost_since = self.next_try_s = None
            self.last_frame_s = self.monotonic()
            self.log(f'device back after {down:.1f} s ({self.tries} tries); controls '
                     're-applied')
            return
        interval = min(self.retry_max_s, self.retry_first_s * 2 ** self.tries)
        self.next_try_s = self.monotonic() + interval
