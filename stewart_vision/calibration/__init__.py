"""Calibration of real cameras: intrinsics from board images, extrinsics from the markers.

ROS-free core; the command-line tools in ``stewart_vision.tools`` wrap it. Shared here: the
error type the tools turn into one-line messages and the frame reader for their file inputs
(a folder of .png/.jpg frames, read in name order, or a video file, as the camera node's
``file`` backend takes them).
"""

from __future__ import annotations

import os

import numpy as np

IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff')


class CalibrationError(ValueError):
    """A calibration that cannot be done with the given input; the message says what to do."""


def list_frames(path: str) -> list[str]:
    """Image files of a folder, sorted by name; raises CalibrationError when there are none."""
    if not os.path.isdir(path):
        raise CalibrationError(f'{path!r} is not a folder')
    names = sorted(n for n in os.listdir(path) if n.lower().endswith(IMAGE_EXTENSIONS))
    if not names:
        raise CalibrationError(f'no .png/.jpg images in {path!r}')
    return [os.path.join(path, n) for n in names]


def iter_frames(path: str, step: int = 1):
    """Yield (name, BGR uint8 image) from a folder of images or a video file.

    Args:
        path: folder of .png/.jpg frames (name order) or a video file OpenCV can read.
        step: keep every step-th frame (videos of a board waved slowly are mostly duplicates).
    Raises:
        CalibrationError: the path is missing, empty or unreadable.
    """
    import cv2
    if not os.path.exists(path):
        raise CalibrationError(f'input {path!r} does not exist')
    step = max(1, int(step))
    if os.path.isdir(path):
        for index, file in enumerate(list_frames(path)):
            if index % step:
                continue
            image = cv2.imread(file, cv2.IMREAD_COLOR)
            if image is None:
                raise CalibrationError(f'cannot read image {file!r}')
            yield os.path.basename(file), image
        return
    capture = cv2.VideoCapture(path)
    if not capture.isOpened():
        raise CalibrationError(f'cannot open {path!r} as a video (or give a folder of images)')
    index = 0
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                break
            if index % step == 0:
                yield f'frame_{index:06d}', image
            index += 1
    finally:
        capture.release()
    if index == 0:
        raise CalibrationError(f'video {path!r} has no frames')


def to_gray(image: np.ndarray) -> np.ndarray:
    """8-bit grey image from a grey, BGR or BGRA image."""
    import cv2
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
