"""The compression-aware corner fit (detection.jpeg_fit) and the JPEG quality read back from a
frame's quantisation table, against independent truth: squares of known corners rendered with
exact area coverage and put through OpenCV's (libjpeg's) encoder, and OpenCV's own tables."""

import cv2
import numpy as np
import pytest
from scipy.special import ndtr

from stewart_vision.detection import edge_kernels, jpeg_fit
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.detection.synthetic import random_square, render_marker
from stewart_vision.sim.webcam import jpeg_round_trip


def _encode(img, quality, ext='.jpg'):
    ok, data = cv2.imencode(ext, img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return data.tobytes()


@pytest.mark.parametrize('quality', [5, 25, 50, 51, 60, 75, 80, 95, 100])
def test_quality_is_read_back_from_an_opencv_jpeg(quality):
    img = np.random.default_rng(quality).integers(0, 256, (24, 40, 3), dtype=np.uint8)
    data = _encode(img, quality)
    assert jpeg_fit.jpeg_quality(data) == quality
    # the luma table in the file is the one quant_table builds (not only the nearest)
    np.testing.assert_array_equal(jpeg_fit._luma_dqt(data), jpeg_fit.quant_table(quality))


def test_quality_of_what_is_no_jpeg_is_none():
    img = np.zeros((8, 8, 3), np.uint8)
    assert jpeg_fit.jpeg_quality(_encode(img, 0, '.png')) is None
    assert jpeg_fit.jpeg_quality(b'') is None
    assert jpeg_fit.jpeg_quality(b'\xff\xd8\xff\xda') is None
    with pytest.raises(ValueError, match='1..100'):
        jpeg_fit.quant_table(0)


def _model_coefficients(p, px, py, centre):
    """jpeg_fit's model written out directly: the luma of the product of four blurred
    half-planes between two level planes at the pixel centres, then each block's DCT."""
    c = p[:8].reshape(4, 2)
    cen = c.mean(axis=0)
    xn, yn = (px - centre[0]) / 100.0, (py - centre[1]) / 100.0
    cov = np.ones_like(px)
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        e = b - a
        n = np.array([-e[1], e[0]]) / np.hypot(*e)
        if np.dot(cen - a, n) < 0:
            n = -n
        cov = cov * ndtr(((px - a[0]) * n[0] + (py - a[1]) * n[1]) / p[8 + k])
    y_in = p[12] + p[13] * xn + p[14] * yn
    y_out = p[15] + p[16] * xn + p[17] * yn
    return jpeg_fit._DCT @ (y_out + (y_in - y_out) * cov) @ jpeg_fit._DCT.T


def test_normal_equations_match_finite_differences_of_the_model():
    # a 40 px square over 7x7 blocks, one of them bent by a lens (pixel centres off the grid)
    p = np.array([10.3, 12.1, 50.2, 14.7, 48.1, 52.9, 8.2, 50.3,
                  0.5, 0.6, 0.4, 0.45, 60.0, 3.0, -2.0, 200.0, 1.0, 4.0])
    yy, xx = np.mgrid[0:56, 0:56].astype(float)
    blocks = lambda a: a.reshape(7, 8, 7, 8).transpose(0, 2, 1, 3).reshape(49, 8, 8)  # noqa
    px, py = blocks(xx), blocks(yy)
    px[3] += 0.3 * np.sin(py[3])
    centre = np.array([29.0, 31.0])
    w = 1.0 / np.sqrt(jpeg_fit.quant_table(60) ** 2 / 12.0 + 4.0)
    obs = _model_coefficients(p, px, py, centre) + np.random.default_rng(0).normal(
        0.0, 5.0, (49, 8, 8))
    dct_xn = jpeg_fit._DCT @ ((px - centre[0]) / 100.0) @ jpeg_fit._DCT.T
    dct_yn = jpeg_fit._DCT @ ((py - centre[1]) / 100.0) @ jpeg_fit._DCT.T
    ata, atr = edge_kernels.jpeg_normal_equations(p, px, py, centre, obs, w, jpeg_fit._DCT,
                                                  dct_xn, dct_yn)
    jac = []
    for i in range(p.size):
        h = 1e-5
        hi, lo = p.copy(), p.copy()
        hi[i] += h
        lo[i] -= h
        jac.append(((_model_coefficients(hi, px, py, centre)
                     - _model_coefficients(lo, px, py, centre)) / (2 * h) * w).ravel())
    jac = np.array(jac)
    r = ((obs - _model_coefficients(p, px, py, centre)) * w).ravel()
    np.testing.assert_allclose(ata, jac @ jac.T, rtol=1e-5, atol=1e-6 * np.abs(ata).max())
    np.testing.assert_allclose(atr, jac @ r, rtol=1e-5, atol=1e-6 * np.abs(atr).max())


def _corner_rms(detected, truth):
    best = min(np.linalg.norm(np.roll(o, -s, axis=0) - truth, axis=1).sum()
               for o in (detected, detected[::-1]) for s in range(4))
    for o in (detected, detected[::-1]):
        for s in range(4):
            d = np.linalg.norm(np.roll(o, -s, axis=0) - truth, axis=1)
            if d.sum() == best:
                return d


@pytest.mark.parametrize('quality, bound_px', [(60, 0.015), (80, 0.010)])
def test_jpeg_squares_are_fitted_to_their_true_corners(quality, bound_px):
    # Exact-coverage squares (60-80 px sides) through libjpeg at 4:2:0: the edge fit alone
    # is off by the blocks' quantisation; told the quality, the corners come within bound_px.
    rng = np.random.default_rng(3)
    plain, told = [], []
    for _ in range(8):
        truth = random_square(rng, 320, 240, side_px=(60, 80))
        img = jpeg_round_trip(render_marker(320, 240, truth), quality)
        d0 = detect_marker(img, DetectorConfig(scale_factor=15))
        d1 = detect_marker(img, DetectorConfig(scale_factor=15, jpeg_quality=quality))
        assert d0.found and d1.found
        plain.extend(_corner_rms(d0.corners, truth))
        told.extend(_corner_rms(d1.corners, truth))
    rms_plain = float(np.sqrt(np.mean(np.square(plain))))
    rms_told = float(np.sqrt(np.mean(np.square(told))))
    assert rms_told < bound_px < rms_plain


def test_quality_zero_leaves_the_edge_fit_and_a_square_at_the_border_falls_back():
    rng = np.random.default_rng(5)
    truth = random_square(rng, 320, 240, side_px=(60, 80))
    img = jpeg_round_trip(render_marker(320, 240, truth), 60)
    a = detect_marker(img, DetectorConfig(scale_factor=15))
    b = detect_marker(img, DetectorConfig(scale_factor=15, jpeg_quality=0))
    np.testing.assert_array_equal(a.corners, b.corners)
    # blocks that leave the image: no refinement (None), the caller keeps the edge fit
    shifted = a.corners - a.corners.min(axis=0) + 2.0
    assert jpeg_fit.refine_corners(img, shifted, 60) is None


@pytest.mark.parametrize('corners', [
    [[100, 80], [160, 80], [160, np.nan], [100, 140]],          # a side's NaN rms upstream
    [[100, 80], [np.inf, 80], [160, 140], [100, 140]],
    [[100, 80], [100, 80], [160, 140], [100, 140]],             # two corners at one point
], ids=['nan', 'inf', 'coincident'])
def test_corners_with_no_square_to_fit_fall_back_without_an_exception(corners):
    img = jpeg_round_trip(render_marker(320, 240, random_square(np.random.default_rng(5), 320,
                                                                240, side_px=(60, 80))), 60)
    assert jpeg_fit.refine_corners(img, np.array(corners, dtype=float), 60) is None


@pytest.mark.parametrize('bad', [-1, 101, 2.5])
def test_config_refuses_a_bad_quality(bad):
    with pytest.raises(ValueError, match='jpeg_quality'):
        DetectorConfig(jpeg_quality=bad).validate()
