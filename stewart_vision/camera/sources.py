"""Image sources behind the camera node: the :class:`Source` interface, a V4L2 device and
recorded files (the simulated camera is ``stewart_vision.sim.source.MujocoSource``, a bag's
camera ``stewart_vision.recording.replay.BagSource``).

A source is open once constructed: the constructor raises with one line saying what to do
when it cannot be (no device, busy device, missing folder: CameraSourceError). Then
``next_frame()`` gives the next frame with its stamp, ``camera_info()`` the camera it images
(the CameraModel that camera_info carries) and ``close()`` releases it. Images are RGB uint8
arrays (H, W, 3).
"""

from __future__ import annotations

from dataclasses import dataclass
import glob
import math
import os
import time
from typing import Protocol, runtime_checkable

import numpy as np

from stewart_vision.camera.model import CameraModel

IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.npy')


class CameraSourceError(RuntimeError):
    """A camera that cannot be opened or read, with a message saying why."""


@dataclass(frozen=True)
class Frame:
    """One frame: the RGB uint8 image (H, W, 3) and its capture stamp on the node's clock (ns),
    None where the source has none (the node stamps it when it publishes); ``jpeg``: the
    bytes of the JPEG the image was decoded from, where a device sent one (V4L2 MJPEG)."""
    image: np.ndarray
    stamp_ns: int | None = None
    jpeg: bytes | None = None     # the JPEG the device sent, unchanged (V4L2 MJPEG), else None


@runtime_checkable
class Source(Protocol):
    """What the camera node reads a frame source through (its ``v4l2``, ``file`` and ``bag``
    backends): opened by its constructor, then these three.

    ``next_frame()`` returns the next frame, something with a ``stamp_ns`` (ns, or None):
    a :class:`Frame` for image sources, a bag's recorded frame (its messages as recorded)
    for :class:`~stewart_vision.recording.replay.BagSource`; None when there is none (the end
    of a file that does not loop, of a bag).
    """

    def next_frame(self): ...

    def camera_info(self) -> CameraModel:
        """The camera the frames are of (intrinsics, distortion; its pose where known)."""

    def close(self) -> None: ...


def _camera_info(source) -> CameraModel:
    if source.camera is None:
        raise CameraSourceError(f'{type(source).__name__} was made without its camera model '
                                '(pass camera=, from camera_info_file)')
    return source.camera


class DriverClock:
    """Maps a driver's capture time on CLOCK_MONOTONIC onto the node's clock.

    V4L2 stamps each buffer with CLOCK_MONOTONIC when the frame was captured (the end of
    exposure / start of transfer, driver-dependent), and OpenCV's CAP_V4L2 backend returns it
    in ``CAP_PROP_POS_MSEC``. The node's clock (system time, or sim time) runs at a different
    origin: at every read the offset ``node_now - monotonic_now`` is sampled (two clock reads
    microseconds apart) and added to the capture time. The residual error is the spread of
    that pair of reads (microseconds) plus the driver's own stamping point; the time ``read()``
    returned (what was used before) lags the capture by the transfer and queueing delay, a
    frame period or more.

    A capture time that is missing (0, non-finite), in the future or older than
    ``max_age_s`` is not trusted: the read time is used and :attr:`fallbacks` counts it.
    """

    def __init__(self, node_clock_ns, monotonic_ns=time.monotonic_ns, max_age_s: float = 1.0):
        self.node_clock_ns = node_clock_ns
        self.monotonic_ns = monotonic_ns
        self.max_age_ns = int(max_age_s * 1e9)
        self.fallbacks = 0

    def stamp_ns(self, driver_msec: float) -> int:
        """Node-clock stamp (ns) of a frame whose driver capture time is ``driver_msec``
        (ms on CLOCK_MONOTONIC)."""
        mono = self.monotonic_ns()
        node = self.node_clock_ns()
        if not (math.isfinite(driver_msec) and driver_msec > 0):
            self.fallbacks += 1
            return node
        capture = int(round(driver_msec * 1e6))
        age = mono - capture
        if age < 0 or age > self.max_age_ns:
            self.fallbacks += 1
            return node
        return node - age


class V4l2Source:
    """A real camera through OpenCV's V4L2 capture, as a driver
    (:mod:`stewart_vision.camera.v4l2_device`): the pixel format (``pixel_format``: auto |
    mjpeg | yuyv) and the controls (``controls``: {name: value}, names of
    ``v4l2_device.CONTROLS``) are set and read back (:attr:`report`).

    With ``node_clock_ns`` (a function returning the node clock in ns), :attr:`last_stamp_ns`
    is the frame's driver capture time mapped onto that clock (:class:`DriverClock`);
    without it, None. On an MJPEG stream :attr:`last_jpeg` (and ``Frame.jpeg``) is the
    frame's JPEG as the device sent it (OpenCV's raw buffer, CAP_PROP_CONVERT_RGB 0), which a
    compressed image can carry unchanged; else None.

    Without :meth:`start`, :meth:`read` and :meth:`next_frame` read the device on the
    caller's thread. After it, a capture thread owns the device, keeps only the newest frame,
    reopens a lost device with back-off (controls re-applied), and :meth:`next_frame` returns
    the newest frame not taken yet or None at once. ``open_capture(device)`` makes a capture
    object (cv2.VideoCapture's surface; default: ``cv2.VideoCapture(device, CAP_V4L2)``);
    ``capture`` is an already open one.
    """

    def __init__(self, device: str, width: int, height: int, fps: float,
                 node_clock_ns=None, capture=None, camera: CameraModel | None = None,
                 pixel_format: str = 'auto', controls: dict | None = None, open_capture=None):
        from stewart_vision.camera import v4l2_device
        self.camera = camera
        if isinstance(device, str) and device.isdigit():
            device = f'/dev/video{device}'
        self.device = device
        self.size, self.fps = (width, height), fps
        self.pixel_format, self.controls = pixel_format, dict(controls or {})
        self._default_open = open_capture is None
        self._open_capture = open_capture or _open_v4l2
        if capture is None:
            if self._default_open and not os.path.exists(device):
                present = sorted(glob.glob('/dev/video*'))
                raise CameraSourceError(
                    f'camera device {device} does not exist (present: {present or "none"}); '
                    'plug the camera in or set the device parameter')
            capture = self._open_capture(device)
        cap = capture
        if cap is None or not cap.isOpened():
            raise CameraSourceError(f'cannot open {device}: busy (used by another program) or '
                                    'not a video capture device')
        try:
            self.report = v4l2_device.configure_capture(cap, width, height, fps, pixel_format,
                                                        self.controls)
        except ValueError as exc:
            cap.release()
            raise CameraSourceError(str(exc)) from None
        self.cap = cap
        self.clock = DriverClock(node_clock_ns) if node_clock_ns is not None else None
        self.last_stamp_ns: int | None = None
        self.last_jpeg: bytes | None = None
        self.capture_thread = None

    def _grab(self) -> Frame | None:
        """One read of the device: the frame, None when it delivered none; BadFrame for one
        that cannot be decoded."""
        import cv2
        from stewart_vision.camera.v4l2_device import decode_frame
        ok, raw = self.cap.read()
        if not ok or raw is None:
            return None
        stamp = None
        if self.clock is not None:
            stamp = self.clock.stamp_ns(float(self.cap.get(cv2.CAP_PROP_POS_MSEC)))
        image, jpeg = decode_frame(raw)
        return Frame(image, stamp, jpeg)

    def _reopen(self) -> bool:
        from stewart_vision.camera import v4l2_device
        if self._default_open and not os.path.exists(self.device):
            return False
        cap = self._open_capture(self.device)
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            return False
        self.report = v4l2_device.configure_capture(cap, *self.size, self.fps,
                                                    self.pixel_format, self.controls)
        self.cap = cap
        return True

    def _release(self) -> None:
        if self.cap is not None:
            cap, self.cap = self.cap, None
            cap.release()

    def _took(self, frame: Frame) -> Frame:
        self.last_stamp_ns, self.last_jpeg = frame.stamp_ns, frame.jpeg
        return frame

    def read(self) -> np.ndarray:
        """The next frame's RGB image, read on this thread (not after :meth:`start`)."""
        from stewart_vision.camera.v4l2_device import BadFrame
        if self.cap is None:
            raise CameraSourceError(f'{self.device} is closed')
        try:
            frame = self._grab()
        except BadFrame as exc:
            raise CameraSourceError(f'{self.device}: {exc}') from None
        if frame is None:
            raise CameraSourceError(f'{self.device} returned no frame (unplugged?)')
        return self._took(frame).image

    def start(self, on_frame=None, log=None, **retry) -> None:
        """Hand the device to a capture thread (see the class doc); ``on_frame()`` is called
        on it after each new frame, ``log(message)`` when the device is lost or back;
        ``retry``: ``retry_first_s``, ``retry_max_s``, ``silent_s`` of NewestFrameThread."""
        from stewart_vision.camera.v4l2_device import NewestFrameThread
        if self.capture_thread is None:
            silent = min(0.5, max(0.2, 3.0 / self.fps)) if self.fps else 0.5
            retry.setdefault('silent_s', silent)
            self.capture_thread = NewestFrameThread(
                self._grab, self._reopen, self._release, name=f'v4l2 {self.device}',
                on_frame=on_frame, log=log, **retry)

    def next_frame(self) -> Frame | None:
        """The next frame, stamped with its driver capture time (None without a node clock);
        after :meth:`start` the newest one not taken yet, None when there is none."""
        if self.capture_thread is not None:
            frame = self.capture_thread.take()
            return None if frame is None else self._took(frame)
        image = self.read()
        return Frame(image, self.last_stamp_ns, self.last_jpeg)

    def health(self, now: float | None = None):
        """The capture thread's :class:`~stewart_vision.camera.v4l2_device.Health` (None
        before :meth:`start`)."""
        return None if self.capture_thread is None else self.capture_thread.health(now)

    def camera_info(self) -> CameraModel:
        return _camera_info(self)

    def close(self) -> None:
        if self.capture_thread is not None:
            self.capture_thread.stop()       # the thread releases the device
        else:
            self._release()


def _open_v4l2(device: str):
    import cv2
    return cv2.VideoCapture(device, cv2.CAP_V4L2)


def list_image_files(folder: str) -> list[str]:
    return sorted(f for f in glob.glob(os.path.join(folder, '*'))
                  if f.lower().endswith(IMAGE_EXTENSIONS))


def read_image_file(path: str) -> np.ndarray:
    """RGB uint8 image from a .png/.jpg/... (OpenCV) or a .npy array file."""
    if path.lower().endswith('.npy'):
        img = np.load(path)
    else:
        import cv2
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise CameraSourceError(f'cannot read image {path}')
        img = img[..., ::-1]
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise CameraSourceError(f'{path}: need an RGB uint8 image, got {img.dtype} {img.shape}')
    return np.ascontiguousarray(img)


class FileSource:
    """Replays a folder of images (sorted by name) or a video file, optionally looping."""

    def __init__(self, path: str, loop: bool = True, camera: CameraModel | None = None):
        self.path, self.loop, self.camera = path, loop, camera
        self._cap = None
        self._files: list[str] = []
        self._index = 0
        if os.path.isdir(path):
            self._files = list_image_files(path)
            if not self._files:
                raise CameraSourceError(f'folder {path} holds no images {IMAGE_EXTENSIONS}')
        elif os.path.isfile(path):
            import cv2
            self._cap = cv2.VideoCapture(path)
            if not self._cap.isOpened():
                raise CameraSourceError(f'cannot open video file {path}')
        else:
            raise CameraSourceError(f'file.path {path!r} is neither a folder of images nor a '
                                    'video file')

    def read(self) -> np.ndarray | None:
        """Next frame, or None at the end when not looping."""
        if self._files:
            if self._index >= len(self._files):
                if not self.loop:
                    return None
                self._index = 0
            img = read_image_file(self._files[self._index])
            self._index += 1
            return img
        import cv2
        ok, frame = self._cap.read()
        if not ok:
            if not self.loop:
                return None
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self._cap.read()
            if not ok:
                return None
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)

    def next_frame(self) -> Frame | None:
        """The next frame (no stamp: a file has no capture time), None at the end when not
        looping."""
        image = self.read()
        return None if image is None else Frame(image)

    def camera_info(self) -> CameraModel:
        return _camera_info(self)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()


def check_camera_matches(camera: CameraModel, image: np.ndarray) -> None:
    if image.shape[:2] != (camera.height, camera.width):
        raise CameraSourceError(
            f'{camera.name}: image is {image.shape[1]}x{image.shape[0]} but its camera_info is '
            f'{camera.width}x{camera.height}; recalibrate or set width/height to match')


def camera_from_files(name: str, camera_info_file: str, extrinsics_file: str = '') -> CameraModel:
    """The camera model of a real camera: its camera_calibration_parsers YAML and, with an
    extrinsics YAML (calibrate_extrinsics), its pose in the base frame."""
    from stewart_vision.camera.model import load_camera_info
    camera = load_camera_info(camera_info_file, name)
    return with_extrinsics(camera, extrinsics_file)


def with_extrinsics(camera: CameraModel, extrinsics_file: str) -> CameraModel:
    """``camera`` with its pose from an extrinsics YAML (unchanged when the name is empty);
    ValueError when the file has no pose for it."""
    if not extrinsics_file:
        return camera
    from stewart_vision.camera.model import load_extrinsics
    poses = load_extrinsics(extrinsics_file)
    if camera.name not in poses:
        raise ValueError(f'{extrinsics_file} has no pose for {camera.name}')
    return camera.with_pose(poses[camera.name])
