"""What a webcam's colour formats do to the marker, and why the shipped marker survives them:
YUYV packing and JPEG round trips decoded by OpenCV, and the detector's corners on exactly
area-sampled synthetic markers against their closed-form corners (no ROS)."""

import cv2
import numpy as np
import pytest

from stewart_vision.detection import synthetic as sm
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.sim.webcam import deliver, yuyv_pack


def test_yuyv_keeps_the_luma_of_every_pixel_and_shares_chroma_between_pixel_pairs():
    img = np.zeros((4, 8, 3), np.uint8)
    img[:, :3] = (200, 40, 50)          # an edge between pixels 2 and 3: inside a pair
    img[:, 3:] = (30, 160, 220)
    packed = yuyv_pack(img)
    y = packed[..., 0].astype(float)
    luma = img @ np.array([0.299, 0.587, 0.114])
    assert np.allclose(y, np.rint(16 + 219 * luma / 255), atol=0.5)
    assert packed[0, 2, 1] != packed[0, 0, 1]           # pair (2, 3) averages both colours
    back = cv2.cvtColor(packed, cv2.COLOR_YUV2RGB_YUY2)  # what a V4L2 client decodes
    flat = yuyv_pack(np.full((2, 4, 3), (120, 180, 60), np.uint8))
    assert np.abs(cv2.cvtColor(flat, cv2.COLOR_YUV2RGB_YUY2).astype(int) -
                  (120, 180, 60)).max() <= 2
    assert np.abs(back[:, :2].astype(int) - (200, 40, 50)).max() <= 2   # whole pairs keep
    assert np.abs(back[:, 2].astype(int) - (200, 40, 50)).max() > 20   # a split pair does not


def test_unknown_encodings_and_odd_widths_are_refused():
    img = np.zeros((4, 6, 3), np.uint8)
    with pytest.raises(ValueError, match='not one of'):
        deliver(img, 'h264')
    with pytest.raises(ValueError, match='even width'):
        deliver(np.zeros((4, 5, 3), np.uint8), 'yuyv')
    assert deliver(img, 'rgb8') is img


def marker_corners(rng, n):
    """n random squares of 60-90 px side, any rotation, in a 320x240 frame."""
    out = []
    for _ in range(n):
        c = rng.uniform((110, 90), (210, 150))
        h = rng.uniform(30, 45)
        a = rng.uniform(0, np.pi / 2)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        out.append(c + np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ rot.T)
    return out


def corner_rms(config, colour, background, encoding, quality=80, n=12):
    rng = np.random.default_rng(3)
    noise = np.random.default_rng(4)
    errors = []
    for corners in marker_corners(rng, n):
        img = sm.render_marker(320, 240, corners, colour=colour, background=background)
        img = np.clip(np.rint(img + noise.normal(0, 2, img.shape)), 0, 255).astype(np.uint8)
        det = detect_marker(deliver(img, encoding, quality), config)
        assert det.found, (encoding, det.message)
        d = np.linalg.norm(det.corners[:, None] - corners[None], axis=2)
        errors.extend(d.min(axis=1))
    return float(np.sqrt(np.mean(np.square(errors))))


def test_the_shipped_marker_keeps_its_corners_through_yuyv_and_mjpeg():
    cfg = DetectorConfig(scale_factor=10)
    plain = corner_rms(cfg, sm.MARKER_RGB, sm.PLATE_RGB, 'rgb8')
    assert plain < 0.02, plain
    assert corner_rms(cfg, sm.MARKER_RGB, sm.PLATE_RGB, 'yuyv') <= 1.2 * plain
    # JPEG's luma quantisation adds ~0.02 px (its colour alone: see the next test).
    for quality, bound_px in ((95, 0.02), (80, 0.04), (60, 0.05)):
        got = corner_rms(cfg, sm.MARKER_RGB, sm.PLATE_RGB, 'mjpeg', quality)
        assert got <= bound_px, (quality, got, plain)


def test_an_iso_luminant_marker_fitted_on_its_colour_loses_its_corners_in_jpeg():
    """The design the package shipped before: green (0.15, 0.7, 0.25) on 0.5 grey has the
    plate's luma, so only its subsampled chroma shows the edge."""
    old = DetectorConfig(scale_factor=10, edge_weights=None)    # the colour score's edges
    plain = corner_rms(old, (38, 178, 64), (128, 128, 128), 'rgb8')
    jpeg = corner_rms(old, (38, 178, 64), (128, 128, 128), 'mjpeg', 80)
    shipped = corner_rms(DetectorConfig(scale_factor=10), sm.MARKER_RGB, sm.PLATE_RGB,
                         'mjpeg', 80)
    assert jpeg > 3 * plain and jpeg > 3 * shipped, (jpeg, plain, shipped)
    # Its luma has no edge at all: the darkness fit finds no clean side.
    img = sm.render_marker(320, 240, marker_corners(np.random.default_rng(3), 1)[0],
                           colour=(38, 178, 64), background=(128, 128, 128))
    assert not detect_marker(img, DetectorConfig(scale_factor=10)).found


def test_a_light_marker_on_a_dark_plate_is_fitted_on_its_luma():
    cfg = DetectorConfig(scale_factor=10, edge_weights=(0.299, 0.587, 0.114))
    plain = corner_rms(cfg, (60, 230, 90), (40, 40, 40), 'rgb8')
    jpeg = corner_rms(cfg, (60, 230, 90), (40, 40, 40), 'mjpeg', 80)
    assert plain < 0.02 and jpeg <= 0.06, (plain, jpeg)


def test_bad_edge_weights_are_refused_with_a_hint():
    img = sm.render_marker(320, 240, marker_corners(np.random.default_rng(3), 1)[0])
    for bad in ((0, 0, 0), (1, 2), (float('nan'), 0, 1)):
        with pytest.raises(ValueError, match='edge_weights'):
            detect_marker(img, DetectorConfig(scale_factor=10, edge_weights=bad))


@pytest.mark.parametrize('exposure_s', [0.0, 0.008])
def test_a_rolling_shutter_shows_each_row_at_its_own_instant(exposure_s):
    """A vertical edge moving at 2000 px/s: in every row the (exactly area-sampled) edge sits
    where it was at that row's instant, to the renders' 1/16 px supersampling and 8 bits."""
    from stewart_vision.sim.webcam import RollingShutter
    h, w, speed, x0 = 60, 100, 2000.0, 50.0
    shutter = RollingShutter(h, readout_s=0.02, exposure_s=exposure_s, stamp_fraction=0.5)
    renders = []
    for t in shutter.offsets_s:
        x = x0 + speed * t
        img = sm.render(w, h, [(sm.Polygon([[x, -5], [w + 5, -5], [w + 5, h + 5], [x, h + 5]]),
                                (200, 200, 200))], background=(0, 0, 0))
        renders.append(img)
    assert len(renders) >= 6
    img = shutter.compose(renders).astype(float)[..., 1]
    edge = w - 0.5 - img.sum(axis=1) / 200.0              # the covered width gives the edge
    want = x0 + speed * 0.02 * (np.arange(h) / (h - 1) - 0.5)
    assert np.abs(edge - want).max() < 0.05, np.abs(edge - want).max()
    assert edge[-1] - edge[0] == pytest.approx(speed * 0.02, abs=0.1)   # 40 px of skew
