"""Coarse-to-fine marker detector against synthetic frames of known geometry.

The frames come from ``stewart_vision.detection.synthetic``: every pixel holds the exact
fraction of its area covered by the marker polygon (16x16 supersampling of edge pixels only;
interior and exterior pixels are exactly 1 or 0), so the true corners, area centroid and area
are known independently of the detector.
"""

import math

import cv2
import numpy as np
import pytest

from stewart_vision.detection import edge_kernels
from stewart_vision.detection import synthetic as sm
from stewart_vision.detection.config import DetectionStatus, DetectorConfig, MarkerDetection
from stewart_vision.detection.detector import detect_marker
from stewart_vision.detection.tracker import MarkerTracker
from stewart_vision.viz.overlay import draw_overlay

CFG = DetectorConfig()


def truth_order(corners):
    """Documented corner order, computed independently: by atan2 around the area centroid
    (clockwise on screen), starting at the corner closest to -135 deg."""
    _, c = sm.polygon_area_centroid(corners)
    ang = np.degrees(np.arctan2(corners[:, 1] - c[1], corners[:, 0] - c[0]))
    idx = list(np.argsort(ang))
    dev = [abs((ang[i] + 135.0 + 180.0) % 360.0 - 180.0) for i in idx]
    s = int(np.argmin(dev))
    return corners[idx[s:] + idx[:s]]


def errors(det, corners):
    area, centroid = sm.polygon_area_centroid(corners)
    truth = truth_order(corners)
    rms = math.sqrt(np.mean(np.sum((det.corners - truth) ** 2, axis=1)))
    return rms, float(np.hypot(*(det.centroid - centroid))), abs(det.area / area - 1.0)


def poses(seed, n, width, height, side):
    rng = np.random.default_rng(seed)
    return [sm.random_square(rng, width, height, side_px=side) for _ in range(n)]


def assert_not_measured(det):
    assert not det.found
    assert det.corners is None and det.centroid is None and math.isnan(det.area)
    assert det.message


# --------------------------------------------------------------------------------------------
# The synthetic renderer itself (the truth used below)
# --------------------------------------------------------------------------------------------

def test_renderer_coverage_sums_to_the_polygon_area():
    corners = poses(0, 1, 320, 240, (80, 90))[0]
    cov = sm.coverage((240, 320), sm.Polygon(corners))
    area, centroid = sm.polygon_area_centroid(corners)
    assert cov.sum() == pytest.approx(area, rel=2e-5)
    yy, xx = np.mgrid[0:240, 0:320]
    m = np.array([(cov * xx).sum(), (cov * yy).sum()]) / cov.sum()
    assert np.hypot(*(m - centroid)) < 2e-3
    assert cov.min() == 0.0 and cov.max() == 1.0


# --------------------------------------------------------------------------------------------
# Accuracy
# --------------------------------------------------------------------------------------------

def test_accuracy_over_random_poses():
    cases = [(640, 480, c) for c in poses(1, 14, 640, 480, (100, 160))]
    cases += [(320, 240, c) for c in poses(2, 6, 320, 240, (60, 90))]
    rms_all = []
    for w, h, corners in cases:
        det = detect_marker(sm.render_marker(w, h, corners), CFG)
        assert det.status is DetectionStatus.FOUND, det.message
        rms, cen, area = errors(det, corners)
        assert rms <= 0.05 and cen <= 0.05 and area <= 1e-3, (rms, cen, area)
        assert det.corners.dtype == np.float64 and det.corners.shape == (4, 2)
        assert det.centroid.shape == (2,)
        assert len(det.edge_points) == 4 and all(e.shape[1] == 2 for e in det.edge_points)
        rms_all.append(rms)
    assert np.mean(rms_all) <= 0.02, rms_all


def test_accuracy_with_noise_sigma_2():
    rng = np.random.default_rng(3)
    for corners in poses(4, 8, 640, 480, (100, 160)):
        img = sm.render_marker(640, 480, corners, noise_sigma=2.0, rng=rng)
        det = detect_marker(img, CFG)
        assert det.found, det.message
        rms, cen, area = errors(det, corners)
        assert rms <= 0.1 and cen <= 0.1 and area <= 2e-3, (rms, cen, area)


def test_accuracy_under_uneven_light():
    gain = sm.gain_ramp(640, 480, 0.6, 1.2, angle_deg=25.0)
    for corners in poses(5, 6, 640, 480, (100, 160)):
        det = detect_marker(sm.render_marker(640, 480, corners, gain=gain), CFG)
        assert det.found, det.message
        rms, cen, area = errors(det, corners)
        assert rms <= 0.05 and cen <= 0.05 and area <= 1e-3, (rms, cen, area)


@pytest.mark.parametrize('blur', [
    pytest.param(lambda img: cv2.blur(img, (5, 5)), id='box-5px'),
    pytest.param(lambda img: cv2.blur(img, (5, 1)), id='box-5px-along-rows'),
    pytest.param(lambda img: cv2.GaussianBlur(img, (0, 0), 1.5), id='gaussian-1.5px')])
def test_accuracy_under_a_symmetric_blur(blur):
    # A symmetric blur (defocus, motion along a row) spreads an edge over more pixels than a
    # sharp one but leaves a straight edge's line where it was, so away from the rounded
    # corners the sides, and the corners where they meet, stay the truth.
    for corners in poses(11, 10, 640, 480, (100, 160)):
        det = detect_marker(blur(sm.render_marker(640, 480, corners)), CFG)
        assert det.found, det.message
        rms, cen, area = errors(det, corners)
        assert rms <= 0.01 and cen <= 0.01 and area <= 1e-4, (rms, cen, area)


def test_other_colour_weights_find_a_red_marker():
    corners = poses(6, 1, 640, 480, (120, 140))[0]
    img = sm.render_marker(640, 480, corners, colour=(200, 40, 50))
    assert not detect_marker(img, CFG).found
    det = detect_marker(img, DetectorConfig(colour_weights=(1.0, -0.5, -0.5)))
    assert det.found, det.message
    assert errors(det, corners)[0] <= 0.05


def test_full_resolution_scan_measures_the_same():
    corners = poses(7, 1, 640, 480, (120, 150))[0]
    img = sm.render_marker(640, 480, corners)
    coarse = detect_marker(img, CFG)
    full = detect_marker(img, DetectorConfig(coarse_enabled=False))
    assert coarse.found and full.found
    assert np.abs(coarse.corners - full.corners).max() < 0.01
    assert len(full.coarse_hits) > 20 * len(coarse.coarse_hits)


def test_non_contiguous_image_gives_the_same_result():
    corners = poses(8, 1, 640, 480, (120, 150))[0]
    img = sm.render_marker(640, 480, corners)
    big = np.zeros((500, 700, 3), np.uint8)
    big[10:490, 30:670] = img
    det_view = detect_marker(big[10:490, 30:670], CFG)
    det = detect_marker(img, CFG)
    assert det_view.found
    np.testing.assert_allclose(det_view.corners, det.corners, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Statuses
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('kind', ['grey', 'black', 'white', 'noise', 'green_noise'])
def test_no_marker_is_not_found(kind):
    rng = np.random.default_rng(9)
    img = {
        'grey': np.full((480, 640, 3), 128, np.uint8),
        'black': np.zeros((480, 640, 3), np.uint8),
        'white': np.full((480, 640, 3), 255, np.uint8),
        'noise': rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
        'green_noise': np.clip(rng.normal((100, 140, 100), 30, (480, 640, 3)), 0,
                               255).astype(np.uint8),
    }[kind]
    det = detect_marker(img, CFG)
    assert_not_measured(det)
    if kind in ('grey', 'black', 'white'):
        assert det.status is DetectionStatus.NOT_FOUND
        assert det.coarse_hits.shape == (0, 2)
    else:   # a marker-coloured noise field may read as a blob cut by the border: never FOUND
        assert det.status is not DetectionStatus.FOUND


SQUARE = np.array([[0, 0], [120, 30], [90, 150], [-30, 120]], float)   # ~124 px, 14 deg


@pytest.mark.parametrize('origin', [(-50, 150), (300, -60), (560, 200), (250, 390), (-40, -40)])
def test_marker_cut_by_the_border(origin):
    det = detect_marker(sm.render_marker(640, 480, SQUARE + origin), CFG)
    assert det.status is DetectionStatus.CUT_BY_BORDER, det.message
    assert_not_measured(det)


def test_marker_touching_the_border_is_cut_but_close_to_it_is_measured():
    sq = SQUARE
    touching = sq + (60.0, 1.5)        # top corner 1.5 px from the top edge: cut
    det = detect_marker(sm.render_marker(640, 480, touching), CFG)
    assert det.status is DetectionStatus.CUT_BY_BORDER
    near = sq + (60.0, 6.0)            # 6 px away: fully visible, measured
    det = detect_marker(sm.render_marker(640, 480, near), CFG)
    assert det.found, det.message
    assert errors(det, near)[0] <= 0.05


def _blob_layers(shape):
    """Marker-coloured blobs around the image centre of a 640x480 frame."""
    c = np.array([320.0, 240.0])
    square = sm.Polygon(c + np.array([[-60, -40], [50, -62], [66, 48], [-44, 64]]))
    return {
        'square': [(square, sm.MARKER_RGB)],
        'long_rectangle': [(sm.Polygon(c + np.array([[-130, -35], [130, -25], [128, 35],
                                                     [-132, 25]])), sm.MARKER_RGB)],
        'disc': [(sm.Disc(c, 80), sm.MARKER_RGB)],
        'triangle': [(sm.Polygon(c + np.array([[-90, 70], [0, -95], [95, 60]])),
                      sm.MARKER_RGB)],
        'l_shape': [(sm.Polygon(c + np.array([[-80, -80], [-20, -80], [-20, 80], [-80, 80]])),
                     sm.MARKER_RGB),
                    (sm.Polygon(c + np.array([[-80, 20], [80, 20], [80, 80], [-80, 80]])),
                     sm.MARKER_RGB)],
        'u_shape': [(sm.Polygon(c + np.array([[-80, -80], [80, -80], [80, 80], [-80, 80]])),
                     sm.MARKER_RGB),
                    (sm.Polygon(c + np.array([[-30, -90], [30, -90], [30, 30], [-30, 30]])),
                     sm.PLATE_RGB)],
        'c_shape': [(sm.Polygon(c + np.array([[-80, -80], [80, -80], [80, 80], [-80, 80]])),
                     sm.MARKER_RGB),
                    (sm.Polygon(c + np.array([[-90, -30], [30, -30], [30, 30], [-90, 30]])),
                     sm.PLATE_RGB)],
        'square_with_hole': [(square, sm.MARKER_RGB), (sm.Disc(c, 30), (60, 60, 60))],
    }[shape]


@pytest.mark.parametrize('shape', ['long_rectangle', 'disc', 'triangle', 'l_shape',
                                   'u_shape', 'c_shape'])
def test_not_square_blobs(shape):
    det = detect_marker(sm.render(640, 480, _blob_layers(shape)), CFG)
    assert det.status is DetectionStatus.NOT_SQUARE, (det.status, det.message)
    assert_not_measured(det)


@pytest.mark.parametrize('shape', ['square', 'disc', 'triangle', 'l_shape', 'u_shape',
                                   'square_with_hole'])
def test_traced_outline_is_each_rows_outer_extent(shape):
    """The outline tracer against the connected component of the full-resolution mask."""
    img = sm.render(640, 480, _blob_layers(shape))
    w = np.array(CFG.colour_weights)
    inside = (img.astype(np.float64) @ w > CFG.score_threshold).astype(np.uint8)
    _, labels = cv2.connectedComponents(inside, connectivity=8)
    comp = labels == labels[240, 275]      # left of the centre: inside every shape
    rows = np.nonzero(comp.any(axis=1))[0]
    cols = np.nonzero(comp.any(axis=0))[0]
    lo = {y: np.nonzero(comp[y])[0].min() for y in rows}
    hi = {y: np.nonzero(comp[y])[0].max() for y in rows}
    for step in (1, 2):
        ys, ls, rs, touch = edge_kernels.trace_blob(img, cols[0], cols[-1], 240, 0, 0, 640, 480,
                                                    step, w, CFG.score_threshold)
        assert touch == 0
        assert ys[0] == rows[0] and ys[-1] == rows[-1]            # exact vertical extent
        assert np.all(np.diff(ys) > 0) and np.all(np.diff(ys) <= step)
        assert [lo[y] for y in ys] == ls.tolist() and [hi[y] for y in ys] == rs.tolist()
        if step == 1:
            assert ys.tolist() == rows.tolist()
    # bounds that cut the blob: clipped intervals, and the flags say which bounds it reached
    x0, y0, x1, y1 = cols[0] + 10, rows[0] + 10, cols[-1] - 5, rows[-1] + 20
    ys, ls, rs, touch = edge_kernels.trace_blob(img, x0, x1 - 1, 240, x0, y0, x1, y1, 2, w,
                                                CFG.score_threshold)
    clipped = np.nonzero(comp[y0:y1, x0:x1].any(axis=1))[0] + y0
    assert ys[0] == y0 and ys[-1] == clipped[-1]
    assert ls.min() == x0 and rs.max() == x1 - 1
    assert touch == 1 | 2 | 4
    # no inside pixel between the seed's columns: nothing
    assert edge_kernels.trace_blob(img, 5, 40, 240, 0, 0, 640, 480, 2, w,
                                   CFG.score_threshold)[0].size == 0


def test_trace_follows_a_thin_slanted_part_between_the_sampled_rows():
    inside = np.array([[1, 0, 0, 0, 0, 0, 0, 0],
                       [1, 1, 1, 1, 1, 1, 0, 0],
                       [0, 0, 1, 1, 1, 1, 1, 0],
                       [0, 0, 0, 1, 1, 1, 1, 1]], np.uint8)
    img = np.zeros(inside.shape + (3,), np.uint8)
    img[..., 1] = 200 * inside
    w = np.array([0.0, 1.0, 0.0])
    left, right = [0, 0, 2, 3], [0, 5, 6, 7]
    for step, rows in ((1, [0, 1, 2, 3]), (2, [0, 1, 3])):
        # step 2: row 2 misses row 0's interval, so row 1 is probed and the trace goes on
        ys, ls, rs, touch = edge_kernels.trace_blob(img, 0, 0, 0, 0, 0, 8, 4, step, w, 100.0)
        assert ys.tolist() == rows
        assert ls.tolist() == [left[y] for y in rows] and rs.tolist() == [right[y] for y in rows]
        assert touch == 1 | 2 | 4 | 8


def test_a_hole_over_the_outermost_coarse_hit_does_not_matter():
    corners = np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float) - 0.5
    img = sm.render(640, 480, [(sm.Polygon(corners), sm.MARKER_RGB),
                               (sm.Disc(np.array([116.0, 165.0]), 12), sm.PLATE_RGB)])
    det = detect_marker(img, CFG)
    assert det.found, det.message
    assert errors(det, corners)[0] <= 0.05


def test_a_hole_in_the_marker_does_not_matter():
    rng = np.random.default_rng(21)
    for _ in range(4):
        corners = sm.random_square(rng, 640, 480, side_px=(110, 130), centre=(320, 240))
        hole = sm.Disc(corners.mean(axis=0) + rng.normal(0, 5, 2), 25)   # over the seed row
        img = sm.render(640, 480, [(sm.Polygon(corners), sm.MARKER_RGB), (hole, (60, 60, 60))])
        det = detect_marker(img, CFG)
        assert det.found, det.message
        assert errors(det, corners)[0] <= 0.05


def test_an_image_all_of_the_marker_colour_is_cut_by_the_border():
    img = np.empty((480, 640, 3), np.uint8)
    img[:] = sm.MARKER_RGB
    det = detect_marker(img, CFG)
    assert det.status is DetectionStatus.CUT_BY_BORDER
    assert_not_measured(det)


def test_tiny_blob_is_not_found():
    corners = poses(10, 1, 640, 480, (12, 13))[0]
    det = detect_marker(sm.render_marker(640, 480, corners), DetectorConfig(scale_factor=4))
    assert det.status is DetectionStatus.NOT_FOUND
    assert 'min_area_px' in det.message


# --------------------------------------------------------------------------------------------
# Distractors
# --------------------------------------------------------------------------------------------

def _marker_and_layers(seed):
    rng = np.random.default_rng(seed)
    corners = sm.random_square(rng, 640, 480, side_px=(110, 130), centre=(170, 200))
    return corners, [(sm.Polygon(corners), sm.MARKER_RGB)]


def test_smaller_same_colour_blob_does_not_move_the_answer():
    corners, layers = _marker_and_layers(11)
    alone = detect_marker(sm.render(640, 480, layers), CFG)
    small = sm.random_square(np.random.default_rng(12), 640, 480, side_px=(60, 70),
                             centre=(500, 330))
    both = detect_marker(sm.render(640, 480, layers + [(sm.Polygon(small), sm.MARKER_RGB)]),
                         CFG)
    assert alone.found and both.found
    assert np.abs(both.corners - alone.corners).max() <= 1e-6
    assert len(both.coarse_hits) > len(alone.coarse_hits)


def test_larger_non_square_blob_far_away_does_not_move_the_answer():
    corners, layers = _marker_and_layers(13)
    alone = detect_marker(sm.render(640, 480, layers), CFG)
    img = sm.render(640, 480, layers + [(sm.Disc((490, 300), 95), sm.MARKER_RGB)])
    both = detect_marker(img, CFG)
    assert alone.found and both.found, both.message
    assert np.abs(both.corners - alone.corners).max() <= 1e-6
    assert errors(both, corners)[0] <= 0.05


# --------------------------------------------------------------------------------------------
# Tracking
# --------------------------------------------------------------------------------------------

def test_tracker_uses_the_tracked_region_then_falls_back():
    rng = np.random.default_rng(14)
    c0 = sm.random_square(rng, 640, 480, side_px=(110, 130), centre=(200, 180))
    tracker = MarkerTracker(CFG)

    det = tracker.detect(sm.render_marker(640, 480, c0))
    assert det.found and not tracker.last_used_tracking
    for step in [(1.3, -0.7), (2.1, 1.4), (12.0, 9.0)]:          # small moves, then a larger
        c0 = c0 + step
        det = tracker.detect(sm.render_marker(640, 480, c0))
        assert det.found and tracker.last_used_tracking, det.message
        assert errors(det, c0)[0] <= 0.05
        assert det.coarse_hits.shape == (0, 2)

    far = c0 + (280, 150)                                         # jumped: coarse scan again
    det = tracker.detect(sm.render_marker(640, 480, far))
    assert det.found and not tracker.last_used_tracking
    assert errors(det, far)[0] <= 0.05 and len(det.coarse_hits) > 0

    det = tracker.detect(np.full((480, 640, 3), 128, np.uint8))  # lost
    assert det.status is DetectionStatus.NOT_FOUND and not tracker.last_used_tracking
    det = tracker.detect(sm.render_marker(640, 480, far))         # back, by the coarse scan
    assert det.found and not tracker.last_used_tracking


def test_search_roi():
    corners = poses(15, 1, 640, 480, (110, 130))[0]
    img = sm.render_marker(640, 480, corners)
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 20
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 20
    det = detect_marker(img, CFG, search_roi=(x0, y0, x1, y1))
    assert det.found and det.coarse_hits.shape == (0, 2)
    assert errors(det, corners)[0] <= 0.05
    assert det.roi[0] <= corners[:, 0].min() and det.roi[2] >= corners[:, 0].max()
    part = detect_marker(img, CFG, search_roi=(x0, y0, (x0 + x1) // 2, y1))
    assert part.status is DetectionStatus.NOT_FOUND
    with pytest.raises(ValueError, match='search_roi'):
        detect_marker(img, CFG, search_roi=(10, 10, 5, 20))
    with pytest.raises(ValueError, match='search_roi'):
        detect_marker(img, CFG, search_roi='everywhere')


# --------------------------------------------------------------------------------------------
# API details
# --------------------------------------------------------------------------------------------

def test_corner_order_is_clockwise_from_top_left():
    c = np.array([320.0, 240.0])
    for deg in (-40, -20, 0, 10, 30, 60, 100, 170):
        a = math.radians(deg)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        sq = np.array([[-60, -60], [60, -60], [60, 60], [-60, 60]]) @ rot.T + c
        det = detect_marker(sm.render_marker(640, 480, sq), CFG)
        assert det.found
        ang = np.degrees(np.arctan2(*(det.corners - det.centroid).T[::-1]))
        assert np.all(np.diff(np.unwrap(np.radians(ang))) > 0)          # clockwise on screen
        first = (ang[0] + 135.0 + 180.0) % 360.0 - 180.0
        assert abs(first) <= 45.0 + 1e-6, ang
        assert np.abs(det.corners - truth_order(sq)).max() < 0.05


class ShiftLens:
    """Pure translation: checks that corners and centroid are mapped back to raw pixels."""

    def undistort_pixels(self, pts):
        return np.asarray(pts) + (100.0, -50.0)

    def distort_pixels(self, pts):
        return np.asarray(pts) - (100.0, -50.0)


def test_lens_hook_with_radial_distortion():
    lens = sm.RadialLens(centre=(320.0, 240.0), k1=-0.08, norm=400.0)
    rng = np.random.default_rng(16)
    worst_plain = 0.0
    for _ in range(3):
        und = sm.random_square(rng, 640, 480, side_px=(120, 140), border=60)
        img = sm.render(640, 480, [(sm.Polygon(und), sm.MARKER_RGB)], lens=lens)
        expected = truth_order(lens.distort_pixels(und))
        det = detect_marker(img, CFG, lens=lens)
        assert det.found, det.message
        rms = math.sqrt(np.mean(np.sum((det.corners - expected) ** 2, axis=1)))
        assert rms <= 0.05, rms
        area, cen = sm.polygon_area_centroid(und)
        assert det.area == pytest.approx(area, rel=1e-3)
        assert np.hypot(*(det.centroid - lens.distort_pixels(cen[None])[0])) <= 0.05
        plain = detect_marker(img, CFG)
        if plain.found:
            worst_plain = max(worst_plain, math.sqrt(np.mean(np.sum(
                (plain.corners - expected) ** 2, axis=1))))
    assert worst_plain > 0.1      # the distortion is strong enough to matter


def test_lens_translation_round_trip():
    corners = poses(17, 1, 640, 480, (110, 130))[0]
    img = sm.render_marker(640, 480, corners)
    det = detect_marker(img, CFG, lens=ShiftLens())
    assert det.found
    assert errors(det, corners)[0] <= 0.05


@pytest.mark.parametrize('image, match', [
    (np.zeros((48, 64, 3), np.float32), 'uint8'),
    (np.zeros((48, 64), np.uint8), r'\(H, W, 3\)'),
    (np.zeros((48, 64, 4), np.uint8), r'\(H, W, 3\)'),
    (np.zeros((0, 0, 3), np.uint8), 'empty'),
    ([[1, 2, 3]], 'numpy array'),
])
def test_bad_images_raise_value_error(image, match):
    with pytest.raises(ValueError, match=match):
        detect_marker(image, CFG)
    with pytest.raises(ValueError, match=match):
        MarkerTracker(CFG).detect(image)


def test_small_images_do_not_crash():
    for shape in [(1, 1, 3), (2, 50, 3), (31, 31, 3), (7, 300, 3)]:
        img = np.zeros(shape, np.uint8)
        img[..., 1] = 200
        det = detect_marker(img, CFG)
        assert not det.found


@pytest.mark.parametrize('field, value, match', [
    ('scale_factor', 0, 'scale_factor'),
    ('scale_factor', 2.5, 'scale_factor'),
    ('colour_weights', (0.0, 0.0, 0.0), 'colour_weights'),
    ('colour_weights', (1.0, 2.0), 'colour_weights'),
    ('colour_weights', (1.0, float('nan'), 0.0), 'colour_weights'),
    ('score_threshold', 0.0, 'score_threshold'),
    ('score_threshold', float('inf'), 'score_threshold'),
    ('min_area_px', -1.0, 'min_area_px'),
    ('roi_margin_px', -2, 'roi_margin_px'),
    ('max_side_ratio', 1.0, 'max_side_ratio'),
    ('coarse_enabled', 'yes', 'coarse_enabled'),
])
def test_config_validation(field, value, match):
    DetectorConfig().validate()
    bad = DetectorConfig(**{field: value})
    with pytest.raises(ValueError, match=match):
        bad.validate()
    with pytest.raises(ValueError, match=match):
        detect_marker(np.zeros((10, 10, 3), np.uint8), bad)
    with pytest.raises(ValueError, match=match):
        MarkerTracker(bad)


def test_draw_overlay():
    corners = poses(18, 1, 640, 480, (110, 130))[0]
    img = sm.render_marker(640, 480, corners)
    before = img.copy()
    det = detect_marker(img, CFG)
    out = draw_overlay(img, det)
    assert out.shape == img.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(img, before)
    assert np.count_nonzero(np.any(out != img, axis=2)) > 500
    lost = detect_marker(np.full((480, 640, 3), 128, np.uint8), CFG)
    out = draw_overlay(np.full((480, 640, 3), 128, np.uint8), lost)
    assert out.shape == (480, 640, 3)


def test_detection_record():
    det = detect_marker(np.full((120, 160, 3), 128, np.uint8), CFG)
    assert isinstance(det, MarkerDetection) and det.found is False
    with pytest.raises(AttributeError):
        det.status = DetectionStatus.FOUND


def test_speed_benchmark_runs():
    import subprocess
    import sys

    from repo_paths import ROOT as root
    out = subprocess.run([sys.executable, '-m', 'benchmarks.bench_detector_speed', '--no-results',
                          '--frames', '3', '--width', '640', '--height', '480', '--side', '120'],
                         cwd=root, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert '| coarse-to-fine (fresh scan each frame) |' in out.stdout
    assert 'Detection rate: coarse-to-fine 3/3' in out.stdout


def test_strong_lens_far_from_the_centre_is_still_a_square():
    """The blob (raw pixels) and the fitted square (undistorted) differ in area by the lens'
    local magnification; the squareness check must compare like with like."""
    lens = sm.RadialLens(centre=(320.0, 240.0), k1=-0.25, norm=400.0)
    c, h = np.array([520.0, 360.0]), 55.0
    a = np.radians(20.0)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    und = c + (np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ rot.T)
    img = sm.render(640, 480, [(sm.Polygon(und), sm.MARKER_RGB)], lens=lens)
    det = detect_marker(img, CFG, lens=lens)
    assert det.found, det.message
    rms = math.sqrt(np.mean(np.sum((det.corners - truth_order(lens.distort_pixels(und))) ** 2,
                                   axis=1)))
    assert rms <= 0.05, rms


def test_warm_up_compiles_and_a_synthetic_square_is_found():
    from stewart_vision.detection.detector import warm_up
    warm_up()
    img = np.empty((120, 160, 3), np.uint8)
    img[:] = sm.PLATE_RGB
    img[30:90, 50:110] = sm.MARKER_RGB
    det = detect_marker(img, DetectorConfig(scale_factor=10))
    assert det.found
    # an axis-aligned, pixel-exact 60x60 square: corners at the pixel edges
    assert np.allclose(np.sort(det.corners[:, 0]), [49.5, 49.5, 109.5, 109.5], atol=0.05)
    assert det.area == pytest.approx(3600, rel=1e-3)
