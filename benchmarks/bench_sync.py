"""Free-running cameras: accuracy of the frame sets against the simulator's ground truth.

The sim's demo trajectory at its default speed (demo_fraction 0.8, 10 ms physics ticks) is run
once; three cameras at ``--rate`` Hz capture it at their own times, each image rendered at the
plate state interpolated at its stamp (what the camera node does with ``mujoco.trigger:
free_running``), detected (MarkerTracker per camera), and fed in stamp order (5 ms latency) to
the estimator's core: FrameSetSynchronizer + SkewCompensatedFusion + MultiviewEstimator. So the
run drives the core directly rather than through DDS, which makes it deterministic (a seed
picks the phases). The ground truth is the physics interpolated at each published stamp.

Rows: (a) triggered, synchronised cameras (one stamp per set); (b) free-running, random
phases, skew compensation on; (c) the same images with ``skew_compensation: false``.
Columns: leg error RMS and max, position and rotation RMS, linear and angular velocity RMS
against the sim's, % of frame sets (capture periods) that gave a leg length, and the median
time of one ``fuse`` call (the estimator's core per set: synchronised sets are one plain fit
plus the motion fit for the twist, skewed ones the motion fit).

    python -m benchmarks.bench_sync                                   # 640x480 and 1280x960
    python -m benchmarks.bench_sync --width 320 --height 240 --duration 3   # CI size

Rows (d), with ``--readout-ms``: synchronised rolling-shutter cameras (each row rendered at its
own instant, the stamp marking the first row, the estimator told each camera's readout); (e)
a webcam: free-running, the longest readout, MJPEG at quality 80. Row (f), with
``--weight-span-s``: (b)'s images with age weights of that span on every set
(``motion_weighting: always``); (b) itself runs pose_estimator's defaults (``auto``).

Targets: (b), (d) and (f) leg RMS <= 1.5 x (a), (e) <= 2 x (a), >= 95 % of sets give legs;
``--check`` exits 1 if missed.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks.common import add_results_args, machine_line, run

os.environ.setdefault('MUJOCO_GL', 'egl')

from stewart_vision.detection.config import DetectorConfig  # noqa: E402
from stewart_vision.detection.tracker import MarkerTracker  # noqa: E402
from stewart_vision.estimation.frame_sync import FrameSetSynchronizer  # noqa: E402
from stewart_vision.estimation.motion import RowTiming, SkewCompensatedFusion  # noqa: E402
from stewart_vision.estimation.multiview import MultiviewEstimator  # noqa: E402
from stewart_vision.estimation.types import measurement_from_detection  # noqa: E402
from stewart_vision.geometry.kinematics import inverse_kinematics  # noqa: E402
from stewart_vision.geometry.platform import load_platform  # noqa: E402
from stewart_vision.sim.interpolation import PoseHistory  # noqa: E402
from stewart_vision.sim.simulation import (  # noqa: E402
    DEMO_FREQUENCIES_HZ, PlatformSimulation, demo_pose)
from stewart_vision.sim.webcam import RollingShutter, deliver  # noqa: E402

MS = 1_000_000
TICK_S = 0.01
WARM_UP_S = 1.0          # the start-up transient of the physics is skipped
LATENCY_NS = 5 * MS


def physics(platform, seconds: float, speed: float = 1.0, fraction: float = 0.8):
    """Per-tick (stamp_ns, pose) and (stamp_ns, linear, angular) of the demo trajectory at
    ``speed`` x its frequencies inside ``fraction`` of the envelope. Raises ValueError when a
    command was clipped at the stroke (the truth would no longer be the demo's motion)."""
    poses, twists = PoseHistory(maxlen=1_000_000), []
    with PlatformSimulation(platform, 16, 12) as sim:
        sim.set_pose(demo_pose(platform, 0.0, fraction, speed))
        while sim.time < seconds:
            target = demo_pose(platform, sim.time + TICK_S, fraction, speed)
            if not sim.set_leg_targets(inverse_kinematics(platform, target).extensions_m[0]):
                raise ValueError(f'speed {speed:g}, fraction {fraction:g}: a leg command was '
                                 f'clipped at the stroke at t = {sim.time:.2f} s')
            sim.step(TICK_S)
            t = int(round(sim.time * 1e9))
            poses.add(t, sim.plate_pose())
            twists.append((t, *sim.plate_twist()))
    return poses, twists


def trajectory_stats(platform, speed: float, fraction: float) -> tuple[float, float, float]:
    """The demo trajectory's lowest and highest frequency (Hz) and peak linear speed (m/s, of
    the plate's origin, sampled every ms over the slowest component's period)."""
    t = np.arange(0.0, 1.0 / (float(DEMO_FREQUENCIES_HZ.min()) * speed), 1e-3)
    p = np.array([demo_pose(platform, x, fraction, speed).position for x in t])
    v = np.linalg.norm(np.diff(p, axis=0), axis=1).max() / 1e-3
    return (float(DEMO_FREQUENCIES_HZ.min()) * speed, float(DEMO_FREQUENCIES_HZ.max()) * speed,
            float(v))


def trajectory_line(platform, speed: float, fraction: float) -> str:
    """The demo trajectory's frequencies and peak linear speed, in words."""
    f_min, f_max, v = trajectory_stats(platform, speed, fraction)
    return (f'demo trajectory x{speed:g} speed, fraction {fraction:g}: components '
            f'{f_min:.2f}-{f_max:.2f} Hz, peak linear speed {v * 1e3:.0f} mm/s')


def twist_at(twists, t_ns):
    times = np.array([t for t, _, _ in twists], dtype=float)
    lin = np.array([v for _, v, _ in twists])
    ang = np.array([w for _, _, w in twists])
    return (np.array([np.interp(t_ns, times, lin[:, i]) for i in range(3)]),
            np.array([np.interp(t_ns, times, ang[:, i]) for i in range(3)]))


def capture(platform, truth, width, height, times: dict, readout_s: float = 0.0,
            encoding: str = 'rgb8'):
    """Detections of each camera at its capture times: [(stamp_ns, camera, measurement)];
    with ``readout_s`` every row at its own instant (a rolling shutter, the stamp marking the
    first row), through a webcam's ``encoding``."""
    events = []
    shutter = RollingShutter(height, readout_s, max_step_s=0.008) if readout_s else None
    with PlatformSimulation(platform, width, height) as sim:
        cameras = sim.cameras()
        trackers = {c: MarkerTracker(DetectorConfig()) for c in cameras}
        for cam, stamps in times.items():
            for t in stamps:
                if shutter is None:
                    sim.set_pose(truth.at(t))
                    image = sim.render(cam)
                else:
                    renders = []
                    for off in shutter.offsets_s:
                        sim.set_pose(truth.at(t + int(round(off * 1e9))))
                        renders.append(sim.render(cam))
                    image = shutter.compose(renders)
                det = trackers[cam].detect(deliver(image, encoding, 80))
                events.append((t, cam, measurement_from_detection(cam, det)))
    events.sort(key=lambda e: (e[0], e[1]))
    return cameras, events


def run_row(platform, cameras, events, truth, twists, compensate: bool, periods: int,
            readout_s: float = 0.0, weight_span_s: float = 0.0):
    """One row; ``weight_span_s`` > 0: age weights of that span on every set (weighting
    always), else pose_estimator's defaults."""
    names = platform.cameras.names
    rows = {c: RowTiming(readout_s, cameras[c].height) for c in names} if readout_s else None
    sync = FrameSetSynchronizer(names, 500 * MS)
    weights = {'weight_span_s': weight_span_s, 'weighting': 'always'} if weight_span_s else {}
    fusion = SkewCompensatedFusion(MultiviewEstimator(platform, cameras), compensate,
                                   **weights)
    legs, pos, rot, lin, ang, skews, fuse_s = [], [], [], [], [], [], []
    for t, cam, meas in events:
        frame_set = sync.add(cam, t, meas, t + LATENCY_NS)
        if frame_set is None:
            continue
        skews.append(frame_set.skew_ns)
        t0 = time.perf_counter()
        result, twist = fusion.fuse(frame_set.items, frame_set.stamps, frame_set.stamp_ns,
                                    rows)
        fuse_s.append(time.perf_counter() - t0)
        if not result.valid:
            continue
        ref = truth.at(frame_set.stamp_ns)
        legs.append(inverse_kinematics(platform, result.pose).extensions_m[0]
                    - inverse_kinematics(platform, ref).extensions_m[0])
        d = ref.distance_to(result.pose)
        pos.append(d[0])
        rot.append(d[1])
        if twist is not None:
            v, w = twist_at(twists, frame_set.stamp_ns)
            lin.append(np.linalg.norm(twist.linear - v))
            ang.append(np.linalg.norm(twist.angular - w))
    legs = np.array(legs)

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float('nan')
    return {'legs_rms_mm': rms(legs) * 1e3, 'legs_max_mm': float(np.abs(legs).max()) * 1e3
            if len(legs) else float('nan'), 'pos_rms_mm': rms(pos) * 1e3,
            'rot_rms_deg': np.degrees(rms(rot)), 'vel_rms_mm_s': rms(lin) * 1e3,
            'ang_rms_mrad_s': rms(ang) * 1e3, 'sets_pct': 100.0 * len(legs) / periods,
            'skew_max_ms': max(skews) / MS if skews else float('nan'),
            'fuse_ms': float(np.median(fuse_s)) * 1e3 if fuse_s else float('nan')}


def bench(width: int, height: int, duration: float, rate: float, seed: int,
          readouts_ms=(), speed: float = 1.0, fraction: float = 0.8,
          weight_span_s: float = 0.0) -> dict:
    platform = load_platform()
    truth, twists = physics(platform, WARM_UP_S + duration + 0.1, speed, fraction)
    period = int(round(1e9 / rate))
    start = int(WARM_UP_S * 1e9)
    k = np.arange(int(duration * rate))
    rng = np.random.default_rng(seed)
    phases = {c: int(rng.uniform(0, period)) for c in platform.cameras.names}
    triggered = {c: start + k * period for c in platform.cameras.names}
    free = {c: start + k * period + phases[c] for c in platform.cameras.names}
    rows = {}
    cameras, events = capture(platform, truth, width, height, triggered)
    rows['(a) triggered, synchronised'] = run_row(platform, cameras, events, truth, twists,
                                                  True, len(k))
    cameras, events = capture(platform, truth, width, height, free)
    rows['(b) free-running, compensated'] = run_row(platform, cameras, events, truth, twists,
                                                    True, len(k))
    rows['(c) free-running, uncompensated'] = run_row(platform, cameras, events, truth,
                                                      twists, False, len(k))
    if weight_span_s:
        rows[f'(f) free-running, compensated, age weights {weight_span_s:g} s'] = run_row(
            platform, cameras, events, truth, twists, True, len(k), 0.0, weight_span_s)
    for ms in readouts_ms:
        cameras, events = capture(platform, truth, width, height, triggered, ms * 1e-3)
        rows[f'(d) rolling shutter {ms:g} ms, synchronised'] = run_row(
            platform, cameras, events, truth, twists, True, len(k), ms * 1e-3)
    if readouts_ms:
        ms = max(readouts_ms)
        cameras, events = capture(platform, truth, width, height, free, ms * 1e-3, 'mjpeg')
        rows[f'(e) webcam: free-running, rolling {ms:g} ms, mjpeg 80'] = run_row(
            platform, cameras, events, truth, twists, True, len(k), ms * 1e-3)
    return {'rows': rows, 'phases_ms': {c: p / MS for c, p in phases.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--width', type=int)
    ap.add_argument('--height', type=int)
    ap.add_argument('--duration', type=float, default=10.0, help='seconds of camera time')
    ap.add_argument('--rate', type=float, default=30.0, help='camera frame rate (Hz)')
    ap.add_argument('--seed', type=int, default=1, help='picks the cameras\' phases')
    ap.add_argument('--readout-ms', default='',
                    help='rolling-shutter rows (d) for these readouts, comma-separated, and a '
                    'webcam row (e) with the longest (default: none)')
    ap.add_argument('--speed', type=float, default=1.0,
                    help='multiplies the demo trajectory\'s frequencies (default 1)')
    ap.add_argument('--fraction', type=float, default=0.8,
                    help='the demo trajectory\'s fraction of the envelope (default 0.8)')
    ap.add_argument('--weight-span-s', type=float, default=0.0,
                    help='adds row (f): (b) with these age weights (motion_weight_span_s)')
    ap.add_argument('--check', action='store_true', help='exit 1 when a target is missed')
    add_results_args(ap)
    args = ap.parse_args(argv)
    try:
        readouts = [float(v) for v in args.readout_ms.split(',') if v.strip()]
    except ValueError:
        ap.error(f'--readout-ms: numbers in ms, comma-separated, got {args.readout_ms!r}')
    sizes = [(args.width, args.height)] if args.width and args.height else \
        [(640, 480), (1280, 960)]
    print(f'Machine: {machine_line()}')
    print(f'{len(sizes)} size(s), {args.duration:g} s of the demo trajectory, three cameras at '
          f'{args.rate:g} Hz')
    print(trajectory_line(load_platform(), args.speed, args.fraction) + '\n')
    print('| size | row | legs RMS (mm) | legs max (mm) | position RMS (mm) | rotation RMS (deg) '
          '| velocity RMS (mm/s) | angular RMS (mrad/s) | sets with legs (%) | max skew (ms) '
          '| fuse median (ms) |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    ok = True
    for w, h in sizes:
        out = bench(w, h, args.duration, args.rate, args.seed, readouts, args.speed,
                    args.fraction, args.weight_span_s)
        for name, r in out['rows'].items():
            print(f'| {w}x{h} | {name} | {r["legs_rms_mm"]:.4f} | {r["legs_max_mm"]:.4f} | '
                  f'{r["pos_rms_mm"]:.4f} | {r["rot_rms_deg"]:.5f} | {r["vel_rms_mm_s"]:.2f} | '
                  f'{r["ang_rms_mrad_s"]:.2f} | {r["sets_pct"]:.1f} | {r["skew_max_ms"]:.1f} | '
                  f'{r["fuse_ms"]:.2f} |')
        a = out['rows']['(a) triggered, synchronised']
        ok &= all(r['legs_rms_mm'] <= (2.0 if n.startswith('(e)') else 1.5) * a['legs_rms_mm']
                  and r['sets_pct'] >= 95.0 for n, r in out['rows'].items()
                  if n[:3] in ('(b)', '(d)', '(e)', '(f)'))
        phases = ', '.join(f'{c} {p:.1f}' for c, p in out['phases_ms'].items())
        print(f'|  | phases (ms): {phases} | | | | | | | | | |')
    print(f'\ntargets ((b), (d), (f) legs RMS <= 1.5 x (a), (e) <= 2 x (a), >= 95 % of sets): '
          f'{"met" if ok else "MISSED"}')
    return 0 if ok or not args.check else 1


if __name__ == '__main__':
    raise SystemExit(run('bench_sync', main))
