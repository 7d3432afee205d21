"""What a webcam's colour format does to an image on its way to the detector (no rclpy).

A UVC webcam never delivers the RGB a renderer makes: it sends YUYV (YUV 4:2:2, one chroma
pair for every two pixels of a row) or MJPEG (JPEG, YUV 4:2:0 chroma and quantised DCT
blocks), and the driver converts that back to RGB. The simulated camera passes its renders
through the same round trip so that tests and benchmarks see what a real one sends:

* ``yuyv``: BT.601 video-range Y'CbCr with each pixel pair's chroma averaged, packed as YUYV
  and decoded by OpenCV's ``COLOR_YUV2RGB_YUY2`` (the conversion a V4L2 client applies);
* ``mjpeg``: a JPEG round trip at ``jpeg_quality`` with 4:2:0 chroma (libjpeg through
  OpenCV, what a webcam's encoder and a client's decoder do);
* ``rgb8``: the render as it is.
"""

from __future__ import annotations

import cv2
import numpy as np

ENCODINGS = ('rgb8', 'yuyv', 'mjpeg')

# BT.601 luma weights and the video-range scale of Y' (16..235) and Cb, Cr (16..240).
_KR, _KB = 0.299, 0.114
_KG = 1.0 - _KR - _KB


def yuyv_pack(rgb: np.ndarray) -> np.ndarray:
    """The YUYV (YUY2) buffer a webcam sends for an RGB uint8 image (H, W even, 3): (H, W, 2)
    uint8, bytes Y0 U Y1 V per pixel pair, the pair's chroma averaged."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[1] % 2:
        raise ValueError(f'yuyv needs an (H, W, 3) image of even width, got {rgb.shape}')
    c = rgb.astype(np.float64) / 255.0
    y = _KR * c[..., 0] + _KG * c[..., 1] + _KB * c[..., 2]
    cb = (c[..., 2] - y) / (2 * (1 - _KB))
    cr = (c[..., 0] - y) / (2 * (1 - _KR))
    cb = 0.5 * (cb[:, 0::2] + cb[:, 1::2])
    cr = 0.5 * (cr[:, 0::2] + cr[:, 1::2])
    out = np.empty(rgb.shape[:2] + (2,), np.uint8)
    out[..., 0] = np.clip(np.rint(16 + 219 * y), 0, 255)
    out[:, 0::2, 1] = np.clip(np.rint(128 + 224 * cb), 0, 255)
    out[:, 1::2, 1] = np.clip(np.rint(128 + 224 * cr), 0, 255)
    return out


def yuyv_round_trip(rgb: np.ndarray) -> np.ndarray:
    """The RGB image a V4L2 client gets from a YUYV webcam that saw ``rgb``."""
    return cv2.cvtColor(yuyv_pack(rgb), cv2.COLOR_YUV2RGB_YUY2)


def jpeg_round_trip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """The RGB image decoded from an MJPEG webcam's JPEG (4:2:0 chroma) of ``rgb``."""
    ok, data = cv2.imencode('.jpg', np.ascontiguousarray(rgb[..., ::-1]), [
        cv2.IMWRITE_JPEG_QUALITY, int(quality),
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420])
    if not ok:
        raise ValueError('OpenCV could not encode the image as JPEG')
    return np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])


def deliver(rgb: np.ndarray, encoding: str, jpeg_quality: int = 80) -> np.ndarray:
    """``rgb`` as a webcam of the given encoding delivers it (see the module doc)."""
    if encoding == 'rgb8':
        return rgb
    if encoding == 'yuyv':
        return yuyv_round_trip(rgb)
    if encoding == 'mjpeg':
        return jpeg_round_trip(rgb, jpeg_quality)
    raise ValueError(f'encoding {encoding!r} is not one of {list(ENCODINGS)}')


class RollingShutter:
    """The rows of a rolling-shutter camera, each exposed at its own instant.

    Row ``y`` of an ``height``-row image is centred on ``readout_s * (y / (height - 1) -
    stamp_fraction)`` after the image stamp (the stamp marks the row ``stamp_fraction`` of the
    way down: 0 the first row, as a V4L2 UVC driver's start-of-exposure stamp) and integrates
    the scene over ``exposure_s`` about it. The scene is rendered at :attr:`offsets_s`, at most
    ``max_step_s`` apart, and each row is the exposure average of the renders interpolated
    linearly in time: the edge fit measures a blend of two renders as the edge between them, so
    the rows move continuously, not in bands (error ~ acceleration x step^2 / 8: 0.6 um at
    4 ms on the demo trajectory).
    """

    def __init__(self, height: int, readout_s: float, exposure_s: float = 0.0,
                 stamp_fraction: float = 0.0, max_step_s: float = 0.004, samples: int = 16):
        if not (readout_s >= 0 and exposure_s >= 0 and max_step_s > 0):
            raise ValueError('readout_s and exposure_s must be >= 0, max_step_s > 0')
        rows = readout_s * (np.arange(height) / max(height - 1, 1) - stamp_fraction)
        within = (np.arange(samples) + 0.5) / samples - 0.5 if exposure_s > 0 else np.zeros(1)
        t = rows[:, None] + exposure_s * within[None, :]        # (H, samples)
        lo, hi = float(t.min()), float(t.max())
        steps = max(1, int(np.ceil((hi - lo) / max_step_s - 1e-9)))
        self.offsets_s = np.linspace(lo, hi, steps + 1) if hi > lo else np.array([lo])
        weights = np.zeros((height, len(self.offsets_s)))
        if len(self.offsets_s) == 1:
            weights[:, 0] = 1.0
        else:
            step = self.offsets_s[1] - self.offsets_s[0]
            k = np.clip(np.floor((t - lo) / step).astype(int), 0, len(self.offsets_s) - 2)
            u = (t - self.offsets_s[k]) / step
            for j in range(t.shape[1]):
                np.add.at(weights, (np.arange(height), k[:, j]), (1 - u[:, j]) / t.shape[1])
                np.add.at(weights, (np.arange(height), k[:, j] + 1), u[:, j] / t.shape[1])
        self.weights = weights.astype(np.float32)               # (H, renders)

    def compose(self, renders) -> np.ndarray:
        """The image from the renders at :attr:`offsets_s` (each (H, W, 3) uint8)."""
        stack = np.asarray(renders, dtype=np.float32)           # (K, H, W, 3)
        out = np.einsum('hk,khwc->hwc', self.weights, stack)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
