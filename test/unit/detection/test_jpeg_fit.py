"""The compression-aware corner fit (detection.jpeg_fit) and the JPEG quality read back from a
frame's quantisation table, against independent truth: squares of known corners rendered with
exact area coverage and put through OpenCV's (libjpeg's) encoder, and OpenCV's own tables."""

import cv2
import numpy as np
import pytest

from stewart_vision.detection import jpeg_fit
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


def test_model_derivatives_match_finite_differences():
    p = np.array([10.3, 12.1, 40.2, 14.7, 38.1, 44.9, 8.2, 41.3,
                  0.5, 0.6, 0.4, 0.45, 60.0, 3.0, -2.0, 200.0, 1.0, 4.0])
    yy, xx = np.mgrid[0:56, 0:56].astype(float)
    centre = np.array([25.0, 28.0])
    model, jac = jpeg_fit._model(p, xx, yy, centre)
    for i in range(p.size):
        h = 1e-6
        q = p.copy()
        q[i] += h
        numeric = (jpeg_fit._model(q, xx, yy, centre)[0] - model) / h
        assert np.abs(numeric - jac[i]).max() < 1e-3 * max(1.0, np.abs(jac[i]).max()), i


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


@pytest.mark.parametrize('bad', [-1, 101, 2.5])
def test_config_refuses_a_bad_quality(bad):
    with pytest.raises(ValueError, match='jpeg_quality'):
        DetectorConfig(jpeg_quality=bad).validate()
