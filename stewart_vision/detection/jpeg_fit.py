"""The compression-aware corner fit of a JPEG (MJPEG) frame, and a JPEG's quality from its
quantisation table (no rclpy).

A JPEG stores each 8x8 block of the luma (blocks anchored at pixel (0, 0)) as its 2-D DCT,
each coefficient rounded to a multiple of its step in the quantisation table (libjpeg's table
scaled by the quality). The error that rounding leaves in the decoded image is not spread
evenly over the pixels: a coefficient of step q carries an error of about q^2 / 12 in
variance, from about 1 (the block's mean at quality 95) to several hundred (the highest
frequencies at quality 60). :func:`refine_corners` therefore fits a model of the marker to
the decoded luma in the block-DCT domain, each coefficient's residual weighted by
``1 / sqrt(q^2 / 12 + sigma^2)`` (generalised least squares, ``sigma`` the sensor noise),
which trusts the coarse, finely quantised content of a block and not the coarsely quantised
detail. The model: the luma ``y_out + (y_in - y_out) * prod_k Phi(d_k / s_k)``, ``d_k`` the
signed distance (px, positive inside) from side ``k`` (corner ``k`` to corner ``k + 1``),
``s_k`` that side's edge width, ``Phi`` the normal CDF, and the levels ``y_in`` and ``y_out``
each a plane (uneven light, vignetting); 18 unknowns (the four corners, four widths, two planes),
solved by Gauss-Newton from the edge fit's corners on the blocks an edge crosses (a pixel
centre within 1 px of a side). Each step's normal equations are a compiled kernel
(``edge_kernels.jpeg_normal_equations``). Why and what it gains: docs/design/edge-fit.md.

:func:`quant_table` is libjpeg's (IJG) luma table at a quality, :func:`jpeg_quality` the
quality an IJG encoder used for a JPEG, read back from the luma table of its DQT segment.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from stewart_vision.detection import edge_kernels

__all__ = ['NOISE_SIGMA', 'jpeg_quality', 'quant_table', 'refine_corners']

# Sensor noise assumed in the weights (grey levels): the weights' floor at fine steps.
NOISE_SIGMA = 2.0
_ITERATIONS = 8
_CONVERGED_PX = 1e-4      # largest corner step that ends the iteration
_MAX_MOVE_PX = 0.5        # a refined corner this far from the edge fit's is not trusted
_BAND_PX = 1.0            # blocks with a pixel centre this close to a side are fitted
_WIDTH0_PX = 0.45         # initial edge width (an area-sampled edge is ~0.3-0.5)
_MIN_SIDE_PX = 1.0        # a shorter side has no edge to fit (and no normal to divide by)

# libjpeg's (IJG, JPEG standard Annex K) luminance quantisation table, natural order.
STD_LUMA_TABLE = np.array([
    16, 11, 10, 16, 24, 40, 51, 61,
    12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77,
    24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101,
    72, 92, 95, 98, 112, 100, 103, 99], dtype=np.float64).reshape(8, 8)
STD_LUMA_TABLE.setflags(write=False)

# The zig-zag scan: position i of a DQT segment's 64 values is natural index _ZIGZAG[i].
_ZIGZAG = np.array(sorted(range(64), key=lambda k: (
    k // 8 + k % 8, (k // 8) if (k // 8 + k % 8) % 2 else (k % 8))))

# Orthonormal 8-point DCT-II: JPEG's coefficients of a block B are DCT @ B @ DCT.T.
_DCT = np.array([[math.sqrt((1 if u == 0 else 2) / 8) * math.cos((2 * x + 1) * u * math.pi / 16)
                  for x in range(8)] for u in range(8)])
_DCT.setflags(write=False)
_COL = np.arange(8.0)[None, :]     # a block's pixel columns and rows from its corner
_ROW = np.arange(8.0)[:, None]


def quant_table(quality: int) -> np.ndarray:
    """libjpeg's luma quantisation table (8, 8) float64 at ``quality`` (1..100, baseline: the
    steps clipped to 1..255), as ``jpeg_set_quality`` builds it."""
    q = int(quality)
    if not 1 <= q <= 100:
        raise ValueError(f'JPEG quality must be 1..100, got {quality!r}')
    scale = 5000 // q if q < 50 else 200 - 2 * q
    return np.clip(np.floor((STD_LUMA_TABLE * scale + 50) / 100), 1, 255)


def _luma_dqt(data: bytes) -> Optional[np.ndarray]:
    """The luma (table 0) quantisation table of a JPEG's DQT segments, natural order."""
    i, n = 2, len(data)
    if data[:2] != b'\xff\xd8':
        return None
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD9, 0xDA):            # end of image, start of scan: no DQT before
            return None
        length = int.from_bytes(data[i + 2:i + 4], 'big')
        if marker == 0xDB:
            j, end = i + 4, min(i + 2 + length, n)
            while j < end:
                precision, table_id = data[j] >> 4, data[j] & 15
                size = 128 if precision else 64
                raw = data[j + 1:j + 1 + size]
                if len(raw) < size:
                    return None
                values = np.frombuffer(raw, dtype='>u2' if precision else np.uint8)
                if table_id == 0:
                    table = np.empty(64)
                    table[_ZIGZAG] = values
                    return table.reshape(8, 8)
                j += 1 + size
        i += 2 + length
    return None


def jpeg_quality(data: bytes) -> Optional[int]:
    """The quality (1..100) at which an IJG-style encoder (libjpeg, OpenCV, most webcams'
    firmware) wrote the JPEG ``data``: the quality whose :func:`quant_table` is nearest to the
    frame's luma table (exact for an IJG table). None when ``data`` has no luma DQT table."""
    table = _luma_dqt(bytes(data))
    if table is None:
        return None
    err = [float(np.abs(quant_table(q) - table).sum()) for q in range(1, 101)]
    return 1 + int(np.argmin(err))


def _blocks(a, by, bx):
    """(nb, 8, 8) blocks (by, bx) of the 2-D array ``a`` whose blocks start at its (0, 0)."""
    return a.reshape(a.shape[0] // 8, 8, a.shape[1] // 8, 8).transpose(0, 2, 1, 3)[by, bx]


def refine_corners(image: np.ndarray, corners, quality: int, lens=None,
                   sigma: float = NOISE_SIGMA) -> Optional[np.ndarray]:
    """The marker's corners (4, 2) refined by the quantisation-aware fit of the module doc,
    from ``corners`` (4, 2), the edge fit's, in cyclic order, undistorted pixels when
    ``lens`` is given (the model is then evaluated at the undistorted pixel centres).

    ``image``: the decoded frame, RGB uint8 (H, W, 3), whose luma (BT.601, JPEG's Y) is
    fitted; ``quality``: the JPEG quality the frame was encoded at (1..100). Returns None
    when the fit cannot be trusted (the marker's blocks leave the image, the solve is
    singular or does not settle, or a corner moves more than 0.5 px from the edge fit's);
    the caller keeps the edge fit's corners then, as it does for corners that are not finite
    or a side shorter than 1 px.
    """
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    if not np.isfinite(c0).all() or \
            np.hypot(*(np.roll(c0, -1, axis=0) - c0).T).min() < _MIN_SIDE_PX:
        return None
    H, W = image.shape[:2]
    raw = c0 if lens is None else np.asarray(lens.distort_pixels(c0), dtype=np.float64)
    if not np.isfinite(raw).all():
        return None
    m = _BAND_PX + 8
    x0 = int(math.floor((raw[:, 0].min() - m) / 8)) * 8
    y0 = int(math.floor((raw[:, 1].min() - m) / 8)) * 8
    x1 = int(math.ceil((raw[:, 0].max() + m) / 8)) * 8
    y1 = int(math.ceil((raw[:, 1].max() + m) / 8)) * 8
    if x0 < 0 or y0 < 0 or x1 > W - W % 8 or y1 > H - H % 8:
        return None                   # partial blocks at the border: JPEG pads them
    image = edge_kernels.kernel_layout(image)      # the one image type the kernels see
    luma, y_in, y_out, near = edge_kernels.jpeg_levels(image, x0, y0, x1, y1, raw - (x0, y0),
                                                       _BAND_PX)
    if not (math.isfinite(y_in) and math.isfinite(y_out)):
        return None
    # the blocks that hold an edge: a pixel centre within _BAND_PX of a side
    by, bx = np.nonzero(near)
    if by.size == 0:
        return None
    obs = _DCT @ _blocks(luma, by, bx) @ _DCT.T
    # the pixel centres, C-contiguous float64 (the one layout the kernel is compiled for)
    px = np.ascontiguousarray(np.broadcast_to((bx * 8 + x0)[:, None, None] + _COL, obs.shape),
                              dtype=np.float64)
    py = np.ascontiguousarray(np.broadcast_to((by * 8 + y0)[:, None, None] + _ROW, obs.shape),
                              dtype=np.float64)
    if lens is not None:
        und = np.asarray(lens.undistort_pixels(np.stack((px.ravel(), py.ravel()), 1)),
                         dtype=np.float64)
        px = np.ascontiguousarray(und[:, 0].reshape(obs.shape))
        py = np.ascontiguousarray(und[:, 1].reshape(obs.shape))
    w = 1.0 / np.sqrt(quant_table(quality) ** 2 / 12.0 + sigma ** 2)
    p = np.concatenate([c0.ravel(), np.full(4, _WIDTH0_PX), [y_in, 0, 0, y_out, 0, 0]])
    centre = c0.mean(axis=0)
    dct_xn = _DCT @ ((px - centre[0]) / 100.0) @ _DCT.T
    dct_yn = _DCT @ ((py - centre[1]) / 100.0) @ _DCT.T
    for _ in range(_ITERATIONS):
        ata, atr = edge_kernels.jpeg_normal_equations(p, px, py, centre, obs, w, _DCT,
                                                      dct_xn, dct_yn)
        try:
            step = np.linalg.solve(ata, atr)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        p = p + step
        p[8:12] = np.abs(p[8:12])
        if np.abs(step[:8]).max() < _CONVERGED_PX:
            break
    else:
        return None
    out = p[:8].reshape(4, 2)
    if not np.all(np.isfinite(out)) or np.abs(out - c0).max() > _MAX_MOVE_PX:
        return None
    return out
