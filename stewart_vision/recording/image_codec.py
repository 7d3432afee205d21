"""JPEG/PNG images as image_transport's compressed plugin carries them in a
sensor_msgs/CompressedImage (OpenCV; no rclpy): ``format`` ``rgb8; jpeg compressed bgr8``
(the original encoding; the codec; the channel order inside it) and ``data`` the file bytes.
Used by the detector's ``image_transport: compressed``, ``record --compressed`` and the replay
of compressed bags."""

from __future__ import annotations

import numpy as np

FORMATS = ('jpeg', 'png')
DEFAULT_JPEG_QUALITY = 90


def decode(fmt: str, data) -> np.ndarray:
    """The RGB uint8 (H, W, 3) array of a CompressedImage's ``data`` whose ``format`` names
    jpeg or png (``rgb8; jpeg compressed bgr8``, ``mono8; png compressed mono8``, or plain
    ``jpeg``): the array the raw path gives for that image. Raises ValueError for another
    format (compressedDepth included) or data that does not decode."""
    import cv2
    text = (fmt or '').lower()
    depth = 'compresseddepth' in text.replace(' ', '')
    if depth or not any(f in text for f in FORMATS):
        raise ValueError(f'compressed image format {fmt!r} is not jpeg or png')
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    if buf.size == 0:
        raise ValueError(f'compressed image ({fmt!r}) has no data')
    try:
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    except cv2.error as exc:
        raise ValueError(f'compressed image ({fmt!r}) does not decode: {exc}') from None
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f'compressed image ({fmt!r}, {buf.size} bytes) does not decode')
    return np.ascontiguousarray(bgr[..., ::-1])


def encode(image: np.ndarray, fmt: str = 'jpeg',
           quality: int = DEFAULT_JPEG_QUALITY) -> tuple[str, bytes]:
    """(format, data) of an RGB uint8 (H, W, 3) array as the compressed plugin writes them;
    raises ValueError for another format or an image OpenCV cannot encode."""
    import cv2
    if fmt not in FORMATS:
        raise ValueError(f'format {fmt!r} is not one of {list(FORMATS)}')
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == 'jpeg' else []
    ok, data = cv2.imencode('.jpg' if fmt == 'jpeg' else '.png',
                            np.ascontiguousarray(np.asarray(image)[..., ::-1]), params)
    if not ok:
        raise ValueError(f'OpenCV could not encode the image as {fmt}')
    return f'rgb8; {fmt} compressed bgr8', data.tobytes()
