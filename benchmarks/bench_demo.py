"""The demo's cost: MuJoCo render time per camera, and the ``pipeline``'s frame rate and
status-line latency, before and after the issue-12 changes, in one run.

* Render cost (this process): median ms of one camera's render at WxH with the scene as
  shipped (MSAA 4x) and, for reference, without MSAA (which the corner accuracy needs: see
  docs/design/in-process-delivery.md); and the cost of a frame set (pose + three renders)
  with one model per camera (before) and one shared scene (after).
* Demo (``python -m stewart_vision.ros.pipeline`` with config/pipeline.yaml at WxH, sim frame
  rate --rate): "before" runs it with STEWART_VISION_INTRA_PROCESS=0 and
  STEWART_VISION_SHARED_SCENE=0 (frames through DDS, a model per camera), "after" as shipped;
  fps (mean over cameras) and latency (median of the status lines' medians; the p99 column is
  the largest status-line p99) after --warmup s.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
from benchmarks.common import ROOT, add_results_args, run  # noqa: E402

import numpy as np  # noqa: E402

# 'fps a:.. b:.. | latency ...' or, on sim time, 'fps (sim time) a:.. | real time x0.62 |
# latency image->legs ...'.
STATUS = re.compile(r'fps (?:\(sim time\) )?(?P<fps>[^|]+)\|(?: real time x(?P<rtf>[\d.]+|nan) '
                    r'\|)? latency(?: image->legs)?\s+(?P<med>[\d.nan]+) ms \(p99\s+'
                    r'(?P<p99>[\d.nan]+)\)')


def render_costs(width, height, n):
    """{label: median ms} of renders at width x height."""
    import mujoco
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.sim.simulation import PlatformSimulation, demo_pose
    from stewart_vision.sim.source import MujocoSource
    platform = load_platform()
    names = platform.cameras.names
    out = {}
    for label, samples in (('one camera, MSAA 4x (as shipped)', None),
                           ('one camera, no MSAA (reference only)', 0)):
        with PlatformSimulation(platform, width, height) as sim:
            if samples is not None:
                sim.model.vis.quality.offsamples = samples
            ts = []
            for i in range(n + 1):
                sim.set_pose(demo_pose(platform, i / 10))
                t0 = time.perf_counter()
                sim.render(names[i % 3])
                ts.append(time.perf_counter() - t0)
            out[label] = float(np.median(ts[1:]) * 1e3)
    for label, share in (('frame set, a model per camera (before)', False),
                         ('frame set, one shared scene (after)', True)):
        sources = [MujocoSource(platform, c, width, height, share=share) for c in names]
        try:
            ts = []
            for i in range(n // 3 + 2):
                pose = demo_pose(platform, i / 10)
                t0 = time.perf_counter()
                for s in sources:
                    s.render(pose)
                ts.append(time.perf_counter() - t0)
            out[label] = float(np.median(ts[1:]) * 1e3)
        finally:
            for s in sources:
                s.close()
    del mujoco
    return out


def run_demo(width, height, rate, duration, warmup, env_extra):
    env = dict(os.environ, PYTHONPATH=ROOT, **env_extra)
    cmd = [sys.executable, '-m', 'stewart_vision.ros.pipeline', '--duration', str(duration),
           '--ros-args', '--params-file', os.path.join(ROOT, 'config', 'pipeline.yaml'),
           '-p', f'width:={width}', '-p', f'height:={height}', '-p', f'frame_rate_hz:={rate}',
           '--log-level', 'warn']
    out = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         env=env, timeout=duration + 120, check=False).stdout
    fps, med, p99 = [], [], []
    lines = [m for m in (STATUS.search(ln) for ln in out.splitlines()) if m]
    for m in lines[int(warmup):]:
        vals = [float(v) for v in re.findall(r':\s*([\d.]+|nan)', m.group('fps'))]
        fps.append(np.mean(vals))
        if m.group('med') != 'nan':
            med.append(float(m.group('med')))
            p99.append(float(m.group('p99')))
    return (float(np.mean(fps)) if fps else np.nan, float(np.median(med)) if med else np.nan,
            float(np.max(p99)) if p99 else np.nan, len(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--rate', type=float, default=10.0, help='sim frame rate (Hz)')
    parser.add_argument('--duration', type=float, default=30.0, help='seconds per demo run')
    parser.add_argument('--warmup', type=float, default=5, help='status lines skipped')
    parser.add_argument('--renders', type=int, default=15, help='renders timed per row')
    add_results_args(parser)
    args = parser.parse_args(argv)
    from benchmarks.common import machine_line
    costs = render_costs(args.width, args.height, args.renders)
    print(f'\nRender cost at {args.width}x{args.height} (MUJOCO_GL='
          f'{os.environ.get("MUJOCO_GL")}); {machine_line()}\n')
    print('| render | median ms |\n|---|---|')
    for label, ms in costs.items():
        print(f'| {label} | {ms:.1f} |')
    rows = []
    for label, env in (('before (DDS frames, a model per camera)',
                        {'STEWART_VISION_INTRA_PROCESS': '0', 'STEWART_VISION_SHARED_SCENE': '0'}),
                       ('after (intra-process, one shared scene)', {})):
        rows.append((label, run_demo(args.width, args.height, args.rate, args.duration,
                                     args.warmup, env)))
    print(f'\nDemo (pipeline, {args.width}x{args.height}, {args.rate:g} Hz nominal, '
          f'{args.duration:g} s, first {args.warmup:g} status lines skipped)\n')
    print('| run | fps (mean of cameras) | latency median ms | worst p99 ms | status lines |')
    print('|---|---|---|---|---|')
    for label, (fps, med, p99, n) in rows:
        print(f'| {label} | {fps:.1f} | {med:.1f} | {p99:.1f} | {n} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(run('bench_demo', main))
