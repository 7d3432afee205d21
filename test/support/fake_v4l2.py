"""A fake V4L2 camera: cv2.VideoCapture's surface (isOpened, read, set, get, release) over a
device that captures at its frame rate into a driver queue, can be unplugged and plugged
back, and has the controls it is made with (others: set False, get -1, as OpenCV's V4L2
backend answers)."""

import threading
import time

import cv2
import numpy as np

MJPG = int.from_bytes(b'MJPG', 'little')
YUYV = int.from_bytes(b'YUYV', 'little')


class FakeDevice:
    """The camera behind the captures: ``open(path, api)`` is cv2.VideoCapture's signature
    (so it can stand in for it); ``formats``: the FOURCCs it can give; ``controls``: its
    controls and their values in device units; ``clamp``: {prop: (lo, hi)}."""

    def __init__(self, width=160, height=120, fps=30.0, formats=(YUYV, MJPG), controls=None,
                 clamp=None, queue=4):
        self.width, self.height, self.fps = width, height, fps
        self.formats = formats
        self.initial_controls = dict(controls if controls is not None else {
            cv2.CAP_PROP_AUTO_EXPOSURE: 3, cv2.CAP_PROP_EXPOSURE: 156,
            cv2.CAP_PROP_AUTOFOCUS: 1, cv2.CAP_PROP_FOCUS: 0, cv2.CAP_PROP_AUTO_WB: 1,
            cv2.CAP_PROP_WB_TEMPERATURE: 4600, cv2.CAP_PROP_GAIN: 0})
        self.clamp = clamp or {}
        self.queue_default = queue
        self.buffer_size_settable = True
        self.plugged = True
        self.stalled = False         # read() hangs while True
        self.captures = []           # every capture opened, in order
        self.lock = threading.Lock()
        self.start = time.monotonic()

    def open(self, path=None, api=None):
        cap = FakeCapture(self, opened=self.plugged)
        with self.lock:
            self.captures.append(cap)
        return cap

    def unplug(self):
        self.plugged = False

    def replug(self):
        self.plugged = True

    def frame_index(self, t):
        return int((t - self.start) * self.fps)

    def frame_time(self, index):
        return self.start + index / self.fps

    def image(self, index):
        """Frame ``index``: its number in the first pixel's blue and green bytes (BGR)."""
        img = np.full((self.height, self.width, 3), 60, np.uint8)
        img[0, 0, 0], img[0, 0, 1] = index % 256, (index // 256) % 256
        return img


def frame_number(rgb):
    """The number FakeDevice.image wrote into an RGB image."""
    return int(rgb[0, 0, 2]) + 256 * int(rgb[0, 0, 1])


class FakeCapture:
    def __init__(self, device, opened):
        self.device = device
        self.opened = opened
        self.controls = dict(device.initial_controls)
        self.fourcc = device.formats[0]
        self.convert_rgb = True
        self.buffer_size = device.queue_default
        self.sets = []               # (prop, value) in order
        self.next_index = None       # the oldest frame still in the driver queue
        self.last_capture_ms = 0.0
        self.released = False

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.sets.append((prop, value))
        if not self.opened:
            return False
        if prop == cv2.CAP_PROP_FOURCC:
            if int(value) in self.device.formats:
                self.fourcc = int(value)
                return True
            return False
        if prop == cv2.CAP_PROP_CONVERT_RGB:
            self.convert_rgb = bool(value)
            return True
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            if not self.device.buffer_size_settable:
                return False
            self.buffer_size = int(value)
            return True
        if prop in (cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT, cv2.CAP_PROP_FPS):
            return True
        if prop not in self.controls:
            return False
        lo, hi = self.device.clamp.get(prop, (-1e9, 1e9))
        self.controls[prop] = min(max(round(value), lo), hi)
        return True

    def get(self, prop):
        if not self.opened:
            return -1.0
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.last_capture_ms
        if prop == cv2.CAP_PROP_FOURCC:
            return float(self.fourcc)
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            return float(self.buffer_size)
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(self.device.width)
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(self.device.height)
        if prop == cv2.CAP_PROP_FPS:
            return float(self.device.fps)
        return float(self.controls.get(prop, -1))

    def read(self):
        """The oldest frame in the driver queue (``buffer_size`` deep: older ones were
        dropped by the driver), waiting for the next capture when it is empty."""
        dev = self.device
        while dev.stalled:
            time.sleep(0.01)
        if not self.opened or not dev.plugged:
            time.sleep(0.01)
            return False, None
        now = time.monotonic()
        newest = dev.frame_index(now)
        if self.next_index is None:
            self.next_index = newest
        elif self.next_index < newest - self.buffer_size + 1:      # the driver dropped these
            self.next_index = newest - self.buffer_size + 1
        if self.next_index > newest:
            time.sleep(max(0.0, dev.frame_time(self.next_index) - now))
            if not dev.plugged:
                return False, None
        index = self.next_index
        self.next_index += 1
        self.last_capture_ms = dev.frame_time(index) * 1e3
        bgr = dev.image(index)
        if self.fourcc == MJPG and not self.convert_rgb:
            ok, jpeg = cv2.imencode('.jpg', bgr, [cv2.IMWRITE_JPEG_QUALITY, 100])
            return True, jpeg.reshape(1, -1)
        return True, bgr

    def release(self):
        self.released = True
        self.opened = False
