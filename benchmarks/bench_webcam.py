"""Accuracy of the multiview pipeline on frames degraded the way webcams degrade them.

For N random envelope poses the project's MuJoCo scene renders the three cameras once; each
row then passes the same renders through one effect, detects the markers (``detect_marker``)
and fits the plate (the multiview estimator, synchronised cameras, a plate at rest) and the
leg lengths (inverse kinematics); the truth is the simulator's plate pose. Every row has
Gaussian noise (sigma 2 grey levels) after the effect, as a sensor adds it.

Rows: plain; yuyv (4:2:2 chroma); mjpeg at quality 95, 80 and 60 (4:2:0 chroma, libjpeg);
a 5 px box motion blur along the rows; a warm white-balance cast; vignetting (35 % darker in
the corners); and "webcam": mjpeg 80 with the cast, the vignetting and the blur at once.
The detector is told each MJPEG row's quality (``jpeg_quality``), as the pipeline tells it a
simulated MJPEG camera's, so those rows use the compression-aware corner fit.
Each row's ratio to plain comes with its 90 % bootstrap interval over the poses (the same
resampled poses for the row and for plain), which says how far the pose set decides it.
A plate at rest shows no rolling shutter and no skew: bench_sync has those rows.

    python -m benchmarks.bench_webcam                          # 640x480 and 1280x960, 60 poses
    python -m benchmarks.bench_webcam --sizes 320x240 --poses 3 --check    # CI size

``--check`` exits 1 when a row misses its target: every single-effect row within 1.5x the
plain row's legs RMS and the webcam row within 2x, with at least 95 % of the poses fitted.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import cv2
import numpy as np

from benchmarks.bench_accuracy import amax, rms
from benchmarks.common import add_results_args, machine_info, run

os.environ.setdefault('MUJOCO_GL', 'egl')

from stewart_vision.detection.config import DetectorConfig  # noqa: E402
from stewart_vision.detection.detector import detect_marker  # noqa: E402
from stewart_vision.estimation.multiview import MultiviewEstimator  # noqa: E402
from stewart_vision.estimation.types import measurement_from_detection  # noqa: E402
from stewart_vision.geometry.kinematics import inverse_kinematics  # noqa: E402
from stewart_vision.geometry.platform import load_platform  # noqa: E402
from stewart_vision.sim.webcam import deliver  # noqa: E402

NOISE_SIGMA = 2.0
SINGLE_EFFECT_RATIO, WEBCAM_RATIO, MIN_FITTED = 1.5, 2.0, 0.95
DEFAULT_POSES = 60
BOOTSTRAP_DRAWS = 2000


def blur(img):
    return cv2.blur(img, (5, 1))


# The cast and the vignetting round to the nearest grey level, as a camera's gain stage does:
# truncating (astype alone) would take 0.5 grey levels off on average, unevenly (the plate's and
# the marker's flat levels lose their own fractions, the edge pixels about 0.5), a bias no
# camera has (docs/design/edge-fit.md).
def cast(img):
    return np.clip(np.rint(img * np.array([1.08, 1.0, 0.9])), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=4)
def _vignette_gain(h, w):
    y, x = np.mgrid[0:h, 0:w]
    r2 = ((x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    return (1.0 - 0.35 * r2)[..., None]


def vignette(img):
    return np.clip(np.rint(img * _vignette_gain(*img.shape[:2])), 0, 255).astype(np.uint8)


# name: (effect, the JPEG quality the detector is told: detector.jpeg_quality)
ROWS = {
    'plain': (lambda img: img, 0),
    'yuyv': (lambda img: deliver(img, 'yuyv'), 0),
    'mjpeg 95': (lambda img: deliver(img, 'mjpeg', 95), 95),
    'mjpeg 80': (lambda img: deliver(img, 'mjpeg', 80), 80),
    'mjpeg 60': (lambda img: deliver(img, 'mjpeg', 60), 60),
    'blur 5 px': (blur, 0),
    'colour cast': (cast, 0),
    'vignetting': (vignette, 0),
    'webcam': (lambda img: deliver(vignette(cast(blur(img))), 'mjpeg', 80), 80),
}


def render(platform, width, height, poses):
    from stewart_vision.sim.simulation import PlatformSimulation
    frames = []
    with PlatformSimulation(platform, width, height, 1) as sim:
        cameras = sim.cameras()
        for pose in poses:
            sim.set_pose(pose)
            frames.append((sim.plate_pose(), {n: sim.render(n) for n in platform.cameras.names}))
    return cameras, frames


def measure_rows(platform, cameras, frames, rows, rng):
    """Every row on every pose: per row the pose, rotation and legs errors, and the
    legs errors of each pose (None where the set was not fitted). Each camera's noise is
    drawn once per pose and added after every row's effect, so rows differ by their effect
    only."""
    configs = {name: DetectorConfig(jpeg_quality=q) for name, (_, q) in rows.items()}
    estimators = {name: MultiviewEstimator(platform, cameras) for name in rows}
    out = {name: {'pos': [], 'rot': [], 'legs': [], 'failed': 0, 'per_pose': []}
           for name in rows}
    for gt, images in frames:
        noise = {n: rng.normal(0.0, NOISE_SIGMA, img.shape) for n, img in images.items()}
        true_legs = inverse_kinematics(platform, gt).extensions_m[0]
        for name, (effect, _) in rows.items():
            meas = {}
            for n, img in images.items():
                img = np.clip(np.rint(effect(img) + noise[n]), 0, 255)
                det = detect_marker(img.astype(np.uint8), configs[name])
                meas[n] = measurement_from_detection(n, det)
            s = out[name]
            r = estimators[name].estimate(meas)
            if not r.valid:
                s['failed'] += 1
                s['per_pose'].append(None)
                continue
            t, a = gt.distance_to(r.pose)
            s['pos'].append(t * 1e3)
            s['rot'].append(np.degrees(a))
            legs = (inverse_kinematics(platform, r.pose).extensions_m[0] - true_legs) * 1e3
            s['legs'].extend(legs)
            s['per_pose'].append(np.asarray(legs))
    return out


def ratio_interval(per_pose, plain_per_pose, rng, draws=BOOTSTRAP_DRAWS):
    """The 5th and 95th percentiles of the legs-RMS ratio of a row to plain over bootstrap
    resamples of the poses (the same poses for both rows; poses a row did not fit are left
    out of that row's RMS)."""
    n = len(per_pose)

    def sq(pp):
        s = np.array([0.0 if v is None else float(np.sum(v ** 2)) for v in pp])
        k = np.array([0 if v is None else len(v) for v in pp])
        return s, k
    s1, k1 = sq(per_pose)
    s0, k0 = sq(plain_per_pose)
    idx = rng.integers(0, n, size=(draws, n))
    with np.errstate(invalid='ignore', divide='ignore'):
        r = np.sqrt((s1[idx].sum(1) / k1[idx].sum(1)) / (s0[idx].sum(1) / k0[idx].sum(1)))
    r = r[np.isfinite(r)]
    return (float('nan'), float('nan')) if r.size == 0 else tuple(np.percentile(r, [5, 95]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--sizes', default='640x480,1280x960', help='WxH,... (default 640x480,'
                    '1280x960)')
    ap.add_argument('--poses', type=int, default=DEFAULT_POSES,
                    help=f'random envelope poses (default {DEFAULT_POSES})')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--check', action='store_true', help='exit 1 if a row misses its target')
    add_results_args(ap)
    args = ap.parse_args(argv)
    try:
        sizes = [tuple(int(v) for v in s.lower().split('x')) for s in args.sizes.split(',')]
    except ValueError:
        ap.error(f'--sizes: need WxH[,WxH...], got {args.sizes!r}')
    if args.poses < 1:
        ap.error('--poses must be >= 1')
    platform = load_platform()
    print(machine_info())
    failures = []
    t_start = time.perf_counter()
    for width, height in sizes:
        poses = platform.envelope.sample(np.random.default_rng(args.seed), platform.home_pose,
                                         args.poses)
        cameras, frames = render(platform, width, height, poses)
        print(f'\n{width}x{height}, {args.poses} poses, seed {args.seed}, noise sigma '
              f'{NOISE_SIGMA:g}; synchronised cameras, plate at rest')
        print('\n| frames | legs RMS / max (mm) | position RMS / max (mm) | '
              'rotation RMS / max (deg) | vs plain (legs RMS) | 90 % interval | not fitted |')
        print('|---|---|---|---|---|---|---|')
        stats = measure_rows(platform, cameras, frames, ROWS, np.random.default_rng(1))
        plain = rms(stats['plain']['legs'])
        boot = np.random.default_rng(2)
        for name, s in stats.items():
            legs = rms(s['legs'])
            ratio = legs / plain
            lo, hi = ratio_interval(s['per_pose'], stats['plain']['per_pose'], boot)
            interval = '—' if name == 'plain' else f'{lo:.2f}–{hi:.2f}x'
            print(f"| {name} | {legs:.4f} / {amax(s['legs']):.4f} | "
                  f"{rms(s['pos']):.4f} / {amax(s['pos']):.4f} | "
                  f"{rms(s['rot']):.4f} / {amax(s['rot']):.4f} | {ratio:.2f}x | "
                  f"{interval} | {s['failed']} / {args.poses} |")
            bound = WEBCAM_RATIO if name == 'webcam' else SINGLE_EFFECT_RATIO
            if name != 'plain' and not ratio <= bound:
                failures.append(f'{width}x{height} {name}: {ratio:.2f}x plain > {bound}x')
            if s['failed'] > (1 - MIN_FITTED) * args.poses:
                failures.append(f"{width}x{height} {name}: {s['failed']} poses not fitted")
    print(f'\nTotal {time.perf_counter() - t_start:.1f} s')
    if failures:
        print('MISSED: ' + '; '.join(failures))
    else:
        print(f'All rows within their targets (single effects <= {SINGLE_EFFECT_RATIO}x plain, '
              f'webcam <= {WEBCAM_RATIO}x, >= {MIN_FITTED:.0%} of the poses fitted).')
    return 1 if (args.check and failures) else 0


if __name__ == '__main__':
    sys.exit(run('bench_webcam', main))
