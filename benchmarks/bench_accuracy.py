"""Accuracy of the pose estimators on rendered images: MuJoCo -> detector -> estimate -> IK.

For N random poses of the motion envelope the three cameras are rendered
(PlatformSimulation.set_pose; ground truth = sim.plate_pose()), the markers detected, and the
pose estimated with both methods (the paper method first calibrated with its sweep, rendered in
the same run). Prints per method position / rotation / leg-extension errors (leg extensions
against the IK of the ground-truth pose) and the detector's corner error against the projected
true corners.

    python -m benchmarks.bench_accuracy --poses 100                 # full size, 1280x960
    python -m benchmarks.bench_accuracy --poses 8 --check           # CI
    python -m benchmarks.bench_accuracy --save-frames /tmp/frames   # keep the renders
    python -m benchmarks.bench_accuracy --frames /tmp/frames        # replay them, no renderer

``--check`` exits 1 when the multiview method misses its targets (position <= 0.02 mm RMS,
rotation <= 0.01 deg RMS, legs <= 0.02 mm RMS, nothing rejected). Exit 2: no marker detector.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

from benchmarks.common import add_results_args, machine_info, run

os.environ.setdefault('MUJOCO_GL', 'egl')

from stewart_vision.camera.model import CameraModel  # noqa: E402
from stewart_vision.geometry.kinematics import inverse_kinematics  # noqa: E402
from stewart_vision.calibration.paper import (  # noqa: E402
    calibrate_paper_from_records, default_sweep_heights, sweep_poses)
from stewart_vision.estimation.paper import PaperMethodEstimator  # noqa: E402
from stewart_vision.geometry.platform import load_platform  # noqa: E402
from stewart_vision.geometry.pose import Pose  # noqa: E402
from stewart_vision.estimation.multiview import MultiviewEstimator  # noqa: E402
from stewart_vision.estimation.types import measurement_from_detection  # noqa: E402

TARGETS = {'position_rms_mm': 0.02, 'rotation_rms_deg': 0.01, 'legs_rms_mm': 0.02}


# --- frames: rendered live or replayed from disk -------------------------------------------------
class FrameSource:
    """Renders (and optionally saves) or replays the three cameras' images at given poses."""

    def __init__(self, platform, args):
        self.platform = platform
        self.names = platform.cameras.names
        self.save_dir = args.save_frames
        self.replay_dir = args.frames
        self.render_s = 0.0
        self.rendered = 0
        if self.replay_dir:
            meta = np.load(os.path.join(self.replay_dir, 'meta.npz'))
            self.width, self.height = int(meta['width']), int(meta['height'])
            self.cameras = {n: CameraModel(n, self.width, self.height, meta[f'{n}_k'], None,
                                           Pose(meta[f'{n}_position'], meta[f'{n}_quaternion']))
                            for n in self.names}
            self.sim = None
        else:
            from stewart_vision.sim.simulation import PlatformSimulation
            self.sim = PlatformSimulation(platform, args.width, args.height, args.supersample)
            self.width, self.height = args.width, args.height
            self.cameras = self.sim.cameras()
            if self.save_dir:
                os.makedirs(self.save_dir, exist_ok=True)
                arrays = {'width': self.width, 'height': self.height}
                for n, c in self.cameras.items():
                    arrays.update({f'{n}_k': c.k, f'{n}_position': c.pose.position,
                                   f'{n}_quaternion': c.pose.quaternion})
                np.savez(os.path.join(self.save_dir, 'meta.npz'), **arrays)

    def frames(self, kind: str, poses: list[Pose] | None):
        """Yield (ground-truth pose, {camera: image}) for each pose (live) or saved frame."""
        if self.replay_dir:
            for path in sorted(glob.glob(os.path.join(self.replay_dir, f'{kind}_*.npz'))):
                d = np.load(path)
                yield Pose(d['position'], d['quaternion']), {n: d[n] for n in self.names}
            return
        for i, pose in enumerate(poses):
            t0 = time.perf_counter()
            self.sim.set_pose(pose)
            gt = self.sim.plate_pose()
            images = {n: self.sim.render(n) for n in self.names}
            self.render_s += time.perf_counter() - t0
            self.rendered += len(images)
            if self.save_dir:
                np.savez_compressed(os.path.join(self.save_dir, f'{kind}_{i:04d}.npz'),
                                    position=gt.position, quaternion=gt.quaternion, **images)
            yield gt, images

    def close(self):
        if self.sim is not None:
            self.sim.close()


# --- statistics ----------------------------------------------------------------------------------
def rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a ** 2))) if a.size else float('nan')


def amax(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.max(np.abs(a))) if a.size else float('nan')


def corner_errors(detected: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Per-corner distances (4,) for the cyclic order and direction that match best."""
    best = None
    for order in (detected, detected[::-1]):
        for s in range(4):
            d = np.linalg.norm(np.roll(order, -s, axis=0) - true, axis=1)
            if best is None or d.sum() < best.sum():
                best = d
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--poses', type=int, default=100, help='random envelope poses (default 100)')
    ap.add_argument('--width', type=int, default=1280)
    ap.add_argument('--height', type=int, default=960)
    ap.add_argument('--supersample', type=int, default=1)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--sweep-levels', type=int, default=21,
                    help='heights of the paper calibration sweep (default 21)')
    ap.add_argument('--save-frames', metavar='DIR', help='save renders + ground truth (.npz)')
    ap.add_argument('--frames', metavar='DIR', help='replay frames saved with --save-frames')
    ap.add_argument('--check', action='store_true', help='exit 1 if multiview misses targets')
    add_results_args(ap)
    args = ap.parse_args(argv)
    if args.frames and args.save_frames:
        ap.error('--frames and --save-frames exclude each other')

    try:
        from stewart_vision.detection.config import DetectorConfig
        from stewart_vision.detection.detector import detect_marker
    except ImportError as exc:
        print(f'bench_accuracy: no marker detector (stewart_vision.detection.detector): {exc}',
              file=sys.stderr)
        return 2

    plat = load_platform()
    names = plat.cameras.names
    print(machine_info())
    source = FrameSource(plat, args)
    cfg = DetectorConfig()
    detect_s = [0.0, 0]

    def measure(images):
        out = {}
        for n in names:
            t0 = time.perf_counter()
            det = detect_marker(images[n], cfg)
            detect_s[0] += time.perf_counter() - t0
            detect_s[1] += 1
            out[n] = measurement_from_detection(n, det)
        return out

    t_start = time.perf_counter()
    # 1. The paper method's calibration sweep, rendered and detected like everything else.
    sweep = (None if args.frames else
             sweep_poses(plat, default_sweep_heights(plat, args.sweep_levels)))
    records = [(gt, measure(images)) for gt, images in source.frames('sweep', sweep)]
    paper_cal = calibrate_paper_from_records(plat, records)

    # 2. The test poses.
    rng = np.random.default_rng(args.seed)
    poses = None if args.frames else plat.envelope.sample(rng, plat.home_pose, args.poses)
    estimators = {'multiview': MultiviewEstimator(plat, source.cameras),
                  'paper': PaperMethodEstimator(plat, paper_cal, cameras=source.cameras)}
    stats = {m: {'pos': [], 'rot': [], 'legs': [], 'rejected': 0, 'reasons': [], 'time': []}
             for m in estimators}
    corner_err, missed = [], 0
    n_poses = 0
    for gt, images in source.frames('pose', poses):
        n_poses += 1
        meas = measure(images)
        true_corners = plat.marker_corners_base(gt)
        for i, n in enumerate(names):
            if meas[n].corners is None:
                missed += 1
            else:
                corner_err.extend(corner_errors(meas[n].corners,
                                                source.cameras[n].project(true_corners[i])))
        legs_true = inverse_kinematics(plat, gt).extensions_m[0]
        for method, est in estimators.items():
            t0 = time.perf_counter()
            r = est.estimate(meas)
            stats[method]['time'].append(time.perf_counter() - t0)
            s = stats[method]
            if not r.valid:
                s['rejected'] += 1
                s['reasons'].append(r.reason)
                continue
            t, a = gt.distance_to(r.pose)
            s['pos'].append(t * 1e3)
            s['rot'].append(np.degrees(a))
            s['legs'].extend((inverse_kinematics(plat, r.pose).extensions_m[0] - legs_true) * 1e3)
    source.close()
    total_s = time.perf_counter() - t_start

    print(f'\n{n_poses} poses, {source.width}x{source.height} (supersample {args.supersample}), '
          f'seed {args.seed}; paper calibration: {len(records)} sweep poses at '
          f'{len(paper_cal.heights_m)} heights'
          + (f'; replayed from {args.frames}' if args.frames else ''))
    print('\n| method | position RMS / max (mm) | rotation RMS / max (deg) | '
          'legs RMS / max (mm) | rejected | estimate (ms) |')
    print('|---|---|---|---|---|---|')
    for method, s in stats.items():
        print(f"| {method} | {rms(s['pos']):.4f} / {amax(s['pos']):.4f} | "
              f"{rms(s['rot']):.4f} / {amax(s['rot']):.4f} | "
              f"{rms(s['legs']):.4f} / {amax(s['legs']):.4f} | {s['rejected']} / {n_poses} | "
              f"{1e3 * np.mean(s['time']):.2f} |")
    print(f'\nDetector: corner error vs projected true corners RMS {rms(corner_err):.4f} px, '
          f'max {amax(corner_err):.4f} px over {len(corner_err)} corners; '
          f'{missed} markers not found; {1e3 * detect_s[0] / max(detect_s[1], 1):.2f} ms/image')
    if source.rendered:
        print(f'Rendering: {1e3 * source.render_s / source.rendered:.1f} ms/image '
              f'({source.rendered} images)')
    print(f'Total {total_s:.1f} s')
    for method, s in stats.items():
        for reason in sorted(set(s['reasons']))[:5]:
            print(f'  {method} rejected: {reason}')

    if args.check:
        mv = stats['multiview']
        got = {'position_rms_mm': rms(mv['pos']), 'rotation_rms_deg': rms(mv['rot']),
               'legs_rms_mm': rms(mv['legs'])}
        failures = [f'{k} {got[k]:.4f} > {v}' for k, v in TARGETS.items()
                    if not got[k] <= v]
        if mv['rejected']:
            failures.append(f"{mv['rejected']} poses rejected")
        if failures:
            print('CHECK FAILED (multiview): ' + '; '.join(failures))
            return 1
        print('check passed (multiview): ' + ', '.join(f'{k} <= {v}' for k, v in TARGETS.items()))
    return 0


if __name__ == '__main__':
    sys.exit(run('bench_accuracy', main))
