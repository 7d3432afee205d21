"""Speed of the coarse-to-fine marker detector (paper section 2.2) against baselines.

Single-threaded OpenCV (cv2.setNumThreads(1)).  Rows: the detector with a fresh coarse scan per
frame, the per-camera tracker, the same detector scanning every pixel (coarse_enabled=False),
cv2.aruco.ArucoDetector (DICT_4X4_50) on a same-size frame with a same-size ArUco marker (grey
and RGB input), one full-frame ``img.copy()`` for scale, and the detector on the same frames
through an MJPEG webcam's JPEG at quality 60 (4:2:0), with the edge fit alone and told the
quality (``jpeg_quality=60``: the compression-aware fit, docs/design/edge-fit.md); the
difference of those two rows is what the compression-aware fit costs per marker.  Each method
runs on blocks of 50 consecutive frames, the blocks of all methods alternating so that machine
load affects them alike; the table gives the median and the 90th percentile per frame.

    python -m benchmarks.bench_detector_speed --frames 200
    python -m benchmarks.bench_detector_speed --frames-dir bench_frames/ --check

Without --frames-dir the frames are synthesised (exact-coverage renderer) along a slow random
trajectory (about 1 px and 0.2 deg per frame), so the corner accuracy against the truth is
printed too.  The targets are set for 1280x960 frames; --check exits with status 1 when
one is missed (at any size).
"""

import argparse
import math
import sys
import time

import cv2
import numpy as np

from benchmarks.common import add_results_args, cpu_model, run


from stewart_vision.detection import synthetic as sm  # noqa: E402
from stewart_vision.detection.config import DetectorConfig  # noqa: E402
from stewart_vision.detection.detector import detect_marker  # noqa: E402
from stewart_vision.detection.tracker import MarkerTracker  # noqa: E402
from stewart_vision.sim.webcam import jpeg_round_trip  # noqa: E402

TARGET_FULL_RES = 20.0     # coarse-to-fine at least this many times faster than full-res scan
TARGET_ARUCO = 10.0        # ... than cv2.aruco
MJPEG_QUALITY = 60         # the MJPEG rows' JPEG quality
# ... and faster than one img.copy() of the frame


def load_frames(folder):
    """RGB frames of a folder, read as the camera node's file backend reads them."""
    from stewart_vision.camera.sources import list_image_files, read_image_file
    frames = [read_image_file(path) for path in list_image_files(folder)]
    if not frames:
        raise SystemExit(f'no RGB uint8 .png/.jpg/.npy frames in {folder}')
    return frames


def home_marker_side_px(width, height):
    """Side (px) of marker A in camera_a's image at the home pose, for this image size."""
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.geometry.polygon import polygon_area_centroid
    platform = load_platform()
    camera = nominal_cameras(platform, width, height)[platform.cameras.names[0]]
    corners = camera.project(platform.marker_corners_base(platform.home_pose)[0])
    return math.sqrt(polygon_area_centroid(corners)[0])


def synth_trajectory(n, width, height, rng, side):
    """Corners along a slow random walk (like a moving platform filmed at frame rate)."""
    base = sm.random_square(rng, width, height, side_px=(side, side), perspective=0.02,
                            border=0.25 * min(width, height))
    centre = base.mean(axis=0)
    vel = rng.normal(0, 0.7, 2)
    out = []
    pos = np.zeros(2)
    ang = 0.0
    for _ in range(n):
        vel = 0.9 * vel + rng.normal(0, 0.3, 2)
        pos = np.clip(pos + vel, -0.15 * min(width, height), 0.15 * min(width, height))
        ang += rng.normal(0, 0.003)
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        out.append((base - centre) @ rot.T + centre + pos)
    return out


def ping_pong(n, count):
    """Frame indices 0..n-1, n-2..0, 1.. so that a sequence replays without jumps."""
    if n == 1:
        return [0] * count
    period = list(range(n)) + list(range(n - 2, 0, -1))
    return [period[i % len(period)] for i in range(count)]


def timed(fn, arg):
    t0 = time.perf_counter()
    r = fn(arg)
    return time.perf_counter() - t0, r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--width', type=int, default=1280)
    ap.add_argument('--height', type=int, default=960)
    ap.add_argument('--frames', type=int, default=200, help='frames timed per method')
    ap.add_argument('--frames-dir', default=None,
                    help='folder of RGB .png/.npy frames to replay instead of synthetic ones')
    ap.add_argument('--side', type=float, default=0.0,
                    help='synthetic marker side, px; 0: the platform\'s marker as its camera '
                    'sees it at home at this image size')
    ap.add_argument('--noise', type=float, default=1.0, help='synthetic noise sigma, grey levels')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--full-res-frames', type=int, default=None,
                    help='frames for the (slow) full-resolution row; default min(frames, 50)')
    ap.add_argument('--check', action='store_true', help='exit 1 if a speed target is missed')
    add_results_args(ap)
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error('--frames must be >= 1')

    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    cfg = DetectorConfig()
    truth = None
    if args.frames_dir:
        frames = load_frames(args.frames_dir)
        h, w = frames[0].shape[:2]
        source = f'{len(frames)} frames from {args.frames_dir} ({w}x{h})'
        first = detect_marker(frames[0], cfg)
        side = math.sqrt(first.area) if first.found else args.side
    else:
        w, h = args.width, args.height
        side = args.side or home_marker_side_px(w, h)
        n_render = min(args.frames, 40)
        truth = synth_trajectory(n_render, w, h, rng, side)
        frames = [sm.render_marker(w, h, c, noise_sigma=args.noise, rng=rng) for c in truth]
        source = (f'{n_render} synthetic {w}x{h} frames, marker side {side:.0f} px, '
                  f'noise sigma {args.noise:g}')
    order = ping_pong(len(frames), args.frames)

    # ArUco frames: same size, marker (black square) of the same side, a few rotations
    angles = rng.uniform(7, 23, size=min(len(frames), 8))
    aruco_rgb = [sm.render_aruco_frame(w, h, side, a) for a in angles]
    aruco_grey = [np.ascontiguousarray(f[..., 0]) for f in aruco_rgb]
    aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                    cv2.aruco.DetectorParameters())
    full_cfg = DetectorConfig(coarse_enabled=False)
    jpeg_frames = [jpeg_round_trip(f, MJPEG_QUALITY) for f in frames]
    jpeg_cfg = DetectorConfig(jpeg_quality=MJPEG_QUALITY)
    tracker = MarkerTracker(cfg)
    n_full = args.full_res_frames or min(args.frames, 50)

    times = {k: [] for k in ('c2f', 'track', 'full', 'aruco_grey', 'aruco_rgb', 'copy',
                             'mjpeg_edge', 'mjpeg_fit')}
    found = {k: 0 for k in ('c2f', 'track', 'full', 'aruco_grey', 'aruco_rgb', 'mjpeg_edge',
                            'mjpeg_fit')}
    refined = 0          # MJPEG frames whose corners the compression-aware fit replaced
    used_tracking = 0
    corner_err = []
    for f in frames[:3]:                                   # warm-up (imports, caches)
        detect_marker(f, cfg)
        detect_marker(jpeg_round_trip(f, MJPEG_QUALITY), jpeg_cfg)
        aruco.detectMarkers(aruco_grey[0])
        f.copy()
    c2f = lambda x: detect_marker(x, cfg)                  # noqa: E731
    full = lambda x: detect_marker(x, full_cfg)            # noqa: E731
    told = lambda x: detect_marker(x, jpeg_cfg)            # noqa: E731
    # Each method runs on a block of consecutive frames (as in a per-camera loop); the blocks
    # of all methods alternate so that machine load drifts affect them alike.
    block = 50
    for b0 in range(0, len(order), block):
        idx = order[b0:b0 + block]
        for i in idx:
            dt, _ = timed(np.ndarray.copy, frames[i])
            times['copy'].append(dt)
        for i in idx:
            dt, det = timed(c2f, frames[i])
            times['c2f'].append(dt)
            found['c2f'] += det.found
            if truth is not None and det.found:
                # match each detected corner to the nearest true corner (order-independent)
                d = np.linalg.norm(det.corners[:, None] - truth[i][None], axis=2).min(axis=1)
                corner_err.append(math.sqrt(np.mean(d ** 2)))
        for i in idx:
            dt, det = timed(tracker.detect, frames[i])
            times['track'].append(dt)
            found['track'] += det.found
            used_tracking += tracker.last_used_tracking
        for i in idx:
            if len(times['full']) < n_full:
                dt, det = timed(full, frames[i])
                times['full'].append(dt)
                found['full'] += det.found
        for i in idx:
            dt, edge = timed(c2f, jpeg_frames[i])
            times['mjpeg_edge'].append(dt)
            found['mjpeg_edge'] += edge.found
            dt, det = timed(told, jpeg_frames[i])
            times['mjpeg_fit'].append(dt)
            found['mjpeg_fit'] += det.found
            refined += bool(edge.found and det.found
                            and not np.array_equal(edge.corners, det.corners))
        for j in range(b0, b0 + len(idx)):
            k = j % len(aruco_rgb)
            dt, res = timed(aruco.detectMarkers, aruco_grey[k])
            times['aruco_grey'].append(dt)
            found['aruco_grey'] += res[1] is not None and len(res[1]) > 0
        for j in range(b0, b0 + len(idx)):
            k = j % len(aruco_rgb)
            dt, res = timed(aruco.detectMarkers, aruco_rgb[k])
            times['aruco_rgb'].append(dt)
            found['aruco_rgb'] += res[1] is not None and len(res[1]) > 0

    med = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
    p90 = {k: float(np.percentile(v, 90)) * 1e3 for k, v in times.items()}
    rows = [
        ('coarse-to-fine (fresh scan each frame)', 'c2f'),
        ('coarse-to-fine with tracking', 'track'),
        ('full-resolution scan (coarse_enabled=False)', 'full'),
        ('cv2.aruco ArucoDetector, DICT_4X4_50 (grey input)', 'aruco_grey'),
        ('cv2.aruco ArucoDetector, DICT_4X4_50 (RGB input)', 'aruco_rgb'),
        ('img.copy() of the frame', 'copy'),
        (f'coarse-to-fine, MJPEG {MJPEG_QUALITY} frames, edge fit alone', 'mjpeg_edge'),
        (f'coarse-to-fine, MJPEG {MJPEG_QUALITY} frames, jpeg_quality {MJPEG_QUALITY} '
         '(compression-aware fit)', 'mjpeg_fit'),
    ]
    print(f'CPU: {cpu_model()}; OpenCV {cv2.__version__}, numpy {np.__version__}, '
          f'cv2.setNumThreads(1)')
    print(f'Frames: {source}; {args.frames} timed per method '
          f'({len(times["full"])} for the full-resolution scan)')
    print()
    print('| method | median ms | p90 ms | speed-up vs coarse-to-fine |')
    print('|---|---:|---:|---:|')
    for label, k in rows:
        print(f'| {label} | {med[k]:.3f} | {p90[k]:.3f} | {med[k] / med["c2f"]:.1f}x |')
    print()
    n = len(order)
    print(f'Detection rate: coarse-to-fine {found["c2f"]}/{n}, tracking {found["track"]}/{n} '
          f'({used_tracking} from the tracked state), full-resolution '
          f'{found["full"]}/{len(times["full"])}, ArUco {found["aruco_grey"]}/{n} (grey) '
          f'{found["aruco_rgb"]}/{n} (RGB), MJPEG {MJPEG_QUALITY} {found["mjpeg_edge"]}/{n} '
          f'(edge fit) {found["mjpeg_fit"]}/{n} (compression-aware, {refined} refined)')
    print(f'The compression-aware fit costs {med["mjpeg_fit"] - med["mjpeg_edge"]:.2f} ms a '
          f'marker (median difference of the two MJPEG rows)')
    if corner_err:
        print(f'Corner RMS error vs truth (coarse-to-fine): median '
              f'{np.median(corner_err):.4f} px, max {np.max(corner_err):.4f} px')

    missed = []
    if not med['c2f'] < med['copy']:
        missed.append(f'coarse-to-fine {med["c2f"]:.3f} ms is not faster than img.copy() '
                      f'{med["copy"]:.3f} ms')
    if med['full'] / med['c2f'] < TARGET_FULL_RES:
        missed.append(f'only {med["full"] / med["c2f"]:.1f}x faster than the full-resolution '
                      f'scan (target {TARGET_FULL_RES:g}x)')
    aruco_best = min(med['aruco_grey'], med['aruco_rgb'])
    if aruco_best / med['c2f'] < TARGET_ARUCO:
        missed.append(f'only {aruco_best / med["c2f"]:.1f}x faster than cv2.aruco '
                      f'(target {TARGET_ARUCO:g}x)')
    if truth is not None and found['c2f'] < n:
        missed.append(f'marker found in {found["c2f"]}/{n} frames only')
    full_size = (w, h) == (1280, 960)
    for m in missed:
        # the targets are set for 1280x960 frames; at other sizes they are only reported
        print('MISSED:' if full_size else 'below the 1280x960 target at this size:', m)
    if not missed:
        print('All speed targets met.')
    return 1 if (args.check and missed) else 0


if __name__ == '__main__':
    sys.exit(run('bench_detector_speed', main))
