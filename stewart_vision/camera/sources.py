"""Image sources behind the camera node: a V4L2 device or recorded files (the simulated
camera is ``stewart_vision.sim.source.MujocoSource``).

Every source returns RGB uint8 arrays (H, W, 3). Failures that a user can fix (no device, busy
device, missing folder) raise CameraSourceError with one line saying what to do.
"""

from __future__ import annotations

import glob
import os

import numpy as np

from stewart_vision.camera.model import CameraModel

IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.npy')


class CameraSourceError(RuntimeError):
    """A camera that cannot be opened or read, with a message saying why."""


class V4l2Source:
    """A real camera through OpenCV's V4L2 capture."""

    def __init__(self, device: str, width: int, height: int, fps: float):
        import cv2
        if isinstance(device, str) and device.isdigit():
            device = f'/dev/video{device}'
        if not os.path.exists(device):
            present = sorted(glob.glob('/dev/video*'))
            raise CameraSourceError(
                f'camera device {device} does not exist (present: {present or "none"}); '
                'plug the camera in or set the device parameter')
        cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise CameraSourceError(f'cannot open {device}: busy (used by another program) or '
                                    'not a video capture device')
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        self.device, self.cap = device, cap

    def read(self) -> np.ndarray:
        import cv2
        ok, frame = self.cap.read()
        if not ok or frame is None:
            raise CameraSourceError(f'{self.device} returned no frame (unplugged?)')
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        self.cap.release()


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

    def __init__(self, path: str, loop: bool = True):
        self.path, self.loop = path, loop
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
            raise CameraSourceError(f'file_path {path!r} is neither a folder of images nor a '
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

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()


def check_camera_matches(camera: CameraModel, image: np.ndarray) -> None:
    if image.shape[:2] != (camera.height, camera.width):
        raise CameraSourceError(
            f'{camera.name}: image is {image.shape[1]}x{image.shape[0]} but its camera_info is '
            f'{camera.width}x{camera.height}; recalibrate or set width/height to match')
