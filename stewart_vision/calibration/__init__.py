"""Calibration of real cameras: intrinsics from board images, extrinsics from the markers.

ROS-free core; the command-line tools in ``stewart_vision.tools`` wrap it. Shared here: the
error type the tools turn into one-line messages and the frame reader for their file inputs
(a folder of .png/.jpg frames, read in name order, or a video file, as the camera node's
``file`` backend takes them).
"""

from __future__ import annotations

import os

import numpy as np


class CalibrationError(ValueError):
    """A calibration that cannot be done with the given input; the message says what to do."""


def iter_frames(path: str, step: int = 1):
    """Yield (name, RGB uint8 image) from a folder of images or a video file, read as the
    camera node's ``file`` backend reads them (``stewart_vision.camera.sources``).

    Args:
        path: folder of .png/.jpg frames (name order) or a video file OpenCV can read.
        step: keep every step-th frame (videos of a board waved slowly are mostly duplicates).
    Raises:
        CalibrationError: the path is missing, empty or unreadable.
    """
    from stewart_vision.camera.sources import (CameraSourceError, FileSource, list_image_files,
                                               read_image_file)
    if not os.path.exists(path):
        raise CalibrationError(f'input {path!r} does not exist')
    step = max(1, int(step))
    try:
        if os.path.isdir(path):
            files = list_image_files(path)
            if not files:
                raise CalibrationError(f'no .png/.jpg images in {path!r}')
            for index, file in enumerate(files):
                if index % step == 0:
                    yield os.path.basename(file), read_image_file(file)
            return
        source = FileSource(path, loop=False)
        index = 0
        try:
            while (image := source.read()) is not None:
                if index % step == 0:
                    yield f'frame_{index:06d}', image
                index += 1
        finally:
            source.close()
    except CameraSourceError as exc:
        raise CalibrationError(str(exc)) from None
    if index == 0:
        raise CalibrationError(f'video {path!r} has no frames')


def to_gray(image: np.ndarray) -> np.ndarray:
    """8-bit grey image from a grey, RGB or RGBA image (the package's image convention)."""
    import cv2
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
