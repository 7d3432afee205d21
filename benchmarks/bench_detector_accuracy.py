"""Accuracy of the marker detector on frames rendered by the project's MuJoCo scene.

For N random poses of the motion envelope the three cameras are rendered; the truth is the
scene's own geometry: the markers' corners at the simulator's plate pose (sim.plate_pose()),
projected with each camera's camera_info. A square seen through a pinhole camera is a
quadrilateral, so its true area and area centroid follow from the projected corners in closed
form. Every image is measured as rendered and with added Gaussian noise (sigma 2 grey levels,
rounded and clipped to uint8), by ``detect_marker`` (a fresh coarse-to-fine scan).

    python -m benchmarks.bench_detector_accuracy --poses 50            # full size, 1280x960
    python -m benchmarks.bench_detector_accuracy --poses 4 --width 640 --height 480 --check
    python -m benchmarks.bench_detector_accuracy --frames /tmp/frames  # bench_accuracy's saves

``--check`` exits 1 when a target is missed: as rendered, corner error <= 0.05 px RMS over all
corners, centroid error <= 0.05 px RMS, area error <= 0.1 % for every marker, no marker missed;
with noise, corner error <= 0.1 px RMS.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from benchmarks.bench_accuracy import FrameSource, amax, corner_errors, rms
from benchmarks.common import add_results_args, machine_info, run

os.environ.setdefault('MUJOCO_GL', 'egl')

from stewart_vision.detection.config import DetectorConfig  # noqa: E402
from stewart_vision.detection.detector import detect_marker  # noqa: E402
from stewart_vision.geometry.platform import load_platform  # noqa: E402
from stewart_vision.geometry.polygon import polygon_area_centroid  # noqa: E402

TARGETS = {'clean': {'corner_rms_px': 0.05, 'centroid_rms_px': 0.05, 'area_max_pct': 0.1},
           'noise': {'corner_rms_px': 0.1}}


def add_noise(image, sigma, rng):
    noisy = image.astype(np.float64) + rng.normal(0.0, sigma, image.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--poses', type=int, default=50, help='random envelope poses (default 50)')
    ap.add_argument('--width', type=int, default=1280)
    ap.add_argument('--height', type=int, default=960)
    ap.add_argument('--supersample', type=int, default=1)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--noise', type=float, default=2.0, help='noise sigma, grey levels')
    ap.add_argument('--frames', metavar='DIR',
                    help='replay the pose frames benchmarks.bench_accuracy --save-frames wrote')
    ap.add_argument('--check', action='store_true', help='exit 1 if a target is missed')
    add_results_args(ap)
    args = ap.parse_args(argv)
    if args.poses < 1:
        ap.error('--poses must be >= 1')
    args.save_frames = None

    plat = load_platform()
    names = plat.cameras.names
    print(machine_info())
    source = FrameSource(plat, args)
    rng = np.random.default_rng(args.seed)
    poses = None if args.frames else plat.envelope.sample(rng, plat.home_pose, args.poses)
    noise_rng = np.random.default_rng(args.seed + 1)
    cfg = DetectorConfig()
    err = {k: {'corner': [], 'centroid': [], 'area': [], 'missed': 0}
           for k in ('clean', 'noise')}
    n_poses, sides = 0, []
    t_start = time.perf_counter()
    for gt, images in source.frames('pose', poses):
        n_poses += 1
        true_corners = plat.marker_corners_base(gt)
        for i, n in enumerate(names):
            truth = source.cameras[n].project(true_corners[i])
            area, centroid = polygon_area_centroid(truth)
            sides.append(math.sqrt(area))
            for kind, image in (('clean', images[n]),
                                ('noise', add_noise(images[n], args.noise, noise_rng))):
                det = detect_marker(image, cfg)
                e = err[kind]
                if not det.found:
                    e['missed'] += 1
                    continue
                e['corner'].extend(corner_errors(det.corners, truth))
                e['centroid'].append(float(np.hypot(*(det.centroid - centroid))))
                e['area'].append(100.0 * abs(det.area / area - 1.0))
    source.close()

    n_markers = n_poses * len(names)
    print(f'\n{n_poses} poses x {len(names)} cameras, {source.width}x{source.height} '
          f'(supersample {args.supersample}), seed {args.seed}; marker side '
          f'{min(sides):.0f}-{max(sides):.0f} px'
          + (f'; replayed from {args.frames}' if args.frames else ''))
    print('\n| frames | corner RMS / max (px) | centroid RMS / max (px) | '
          'area error RMS / max (%) | not found |')
    print('|---|---|---|---|---|')
    for kind, label in (('clean', 'as rendered'), ('noise', f'noise sigma {args.noise:g}')):
        e = err[kind]
        print(f"| {label} | {rms(e['corner']):.4f} / {amax(e['corner']):.4f} | "
              f"{rms(e['centroid']):.4f} / {amax(e['centroid']):.4f} | "
              f"{rms(e['area']):.4f} / {amax(e['area']):.4f} | {e['missed']} / {n_markers} |")
    print(f'Total {time.perf_counter() - t_start:.1f} s')

    got = {'clean': {'corner_rms_px': rms(err['clean']['corner']),
                     'centroid_rms_px': rms(err['clean']['centroid']),
                     'area_max_pct': amax(err['clean']['area'])},
           'noise': {'corner_rms_px': rms(err['noise']['corner'])}}
    failures = [f'{kind} {k} {got[kind][k]:.4f} > {v}'
                for kind, t in TARGETS.items() for k, v in t.items() if not got[kind][k] <= v]
    failures += [f"{err[k]['missed']} markers not found ({k})" for k in err if err[k]['missed']]
    if failures:
        print('MISSED: ' + '; '.join(failures))
    else:
        print('All accuracy targets met (as rendered: corners <= 0.05 px RMS, centroids '
              '<= 0.05 px RMS, every area within 0.1 %; with noise: corners <= 0.1 px RMS).')
    return 1 if (args.check and failures) else 0


if __name__ == '__main__':
    sys.exit(run('bench_detector_accuracy', main))
