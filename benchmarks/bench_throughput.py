"""Throughput: replay --duration s of 3 x WxH frame sets at --rate Hz, from frames saved
beforehand, through the detector -> estimator -> IK graph; count sets fused (leg lengths
received) and dropped, latency (last image published to leg_lengths received) and CPU as a
percentage of one core (/proc utime + stime of the benchmark and any node processes).

``--platforms 1 2 3 4`` gives the scaling table: that many platforms (namespaces
/stewart_1 ... /stewart_N) side by side, each with its own three cameras' frames, detector,
estimator and IK. ``--processes 1 2 3 4``: that many platforms as separate processes, one
platform's graph each (as one ``pipeline`` per platform runs it, namespace /stewart_k), started
together, warmed up side by side and measured over the same sets; fused, dropped and latency
are all platforms', CPU is summed over the processes. ``--mode`` compares delivery modes
(benchmarks.graph_runner); every run is a fresh process. The shipped Fast DDS profile
(stewart_vision.ros.transport) is set for the children, as the package's executables set it.
Frames come from --frames-dir (benchmarks.bench_accuracy --save-frames DIR), else a few sets
are rendered and saved to a temporary folder first, then loaded as saved frames.
"""

from __future__ import annotations

import argparse
import os
import tempfile

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from benchmarks.common import ROOT, add_results_args, run  # noqa: E402
from benchmarks.graph_runner import (MODES, FileBarrier, finish_child,  # noqa: E402
                                     load_frames, render_frames, run_child, run_children,
                                     run_graph, save_frames, stats_ms)


def child(args) -> int:
    platform, cameras, sets = load_frames(args.frames_dir)
    first = args.child_first_platform
    namespaces = [f'/stewart_{first + i}' for i in range(args.child_platforms)]
    n_sets = int(round(args.duration * args.rate))
    barrier = FileBarrier(args.child_barrier, args.child_name) if args.child_barrier else None
    res = run_graph(args.child, platform, cameras, sets, args.rate, n_sets, namespaces,
                    barrier=barrier)
    lat, fused, dropped = [], 0, 0
    for rec in res['ns'].values():
        fused += len(rec['received'])
        dropped += len(rec['published']) - len(rec['received'])
        lat += [rec['received'][s] - t for s, t in rec['published'].items()
                if s in rec['received']]
    med, p99 = stats_ms(lat)
    h, w = sets[0][platform.cameras.names[0]].shape[:2]
    finish_child({'fused': fused, 'dropped': dropped, 'published': fused + dropped,
                  'fused_per_s': fused / res['wall_s'], 'median': med, 'p99': p99,
                  'cpu_pct': 100 * res['cpu_s'] / res['wall_s'], 'size': f'{w}x{h}',
                  'wall_s': res['wall_s'], 'latencies_s': lat})
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=60.0, help='seconds replayed')
    parser.add_argument('--rate', type=float, default=30.0, help='frame sets per second')
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=960)
    parser.add_argument('--platforms', type=int, nargs='*', default=None,
                        help='platforms side by side in one process, one row each (e.g. 1 2 '
                        '3 4; default 1 unless --processes is given)')
    parser.add_argument('--processes', type=int, nargs='*', default=[],
                        help='platforms as that many processes, one platform each, one row '
                        'each (e.g. 1 2 3 4)')
    parser.add_argument('--mode', nargs='+', default=['inprocess'], choices=MODES)
    parser.add_argument('--frames-dir', default='',
                        help='frame sets saved by benchmarks.bench_accuracy --save-frames')
    parser.add_argument('--render-sets', type=int, default=30,
                        help='sets to render and save first when no --frames-dir')
    parser.add_argument('--child', default='', help=argparse.SUPPRESS)
    parser.add_argument('--child-platforms', type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument('--child-first-platform', type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument('--child-barrier', default='', help=argparse.SUPPRESS)
    parser.add_argument('--child-name', default='0', help=argparse.SUPPRESS)
    add_results_args(parser)
    args = parser.parse_args(argv)
    if args.child:
        return child(args)

    if args.platforms is None:
        args.platforms = [] if args.processes else [1]
    from benchmarks.common import machine_line
    from stewart_vision.ros.transport import PROFILE_ENV, apply_transport_profile
    profile = apply_transport_profile()      # the children's, as entry.prepare sets it
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.frames_dir
        if not folder:
            platform, cameras, sets = render_frames(args.render_sets, args.width, args.height,
                                                    7, args.rate)
            folder = os.path.join(tmp, 'frames')
            save_frames(folder, cameras, sets)
        common = ['--frames-dir', folder, '--duration', str(args.duration),
                  '--rate', str(args.rate)]
        rows, proc_rows = [], []
        for mode in args.mode:
            for n in args.platforms:
                rows.append((mode, n, run_child('benchmarks.bench_throughput', [
                    '--child', mode, '--child-platforms', str(n), *common])))
            for n in args.processes:
                proc_rows.append((mode, n, combine(run_children('benchmarks.bench_throughput', [
                    ['--child', mode, '--child-platforms', '1',
                     '--child-first-platform', str(k + 1), *common] for k in range(n)]))))
    size = (rows or proc_rows)[0][2]['size']
    profile_note = (f'Fast DDS profile {os.path.relpath(profile, ROOT)}' if profile
                    else f'no {PROFILE_ENV}')
    columns = ('| mode | {} | sets fused / s | fused / published | dropped sets | '
               'latency median / p99 ms | CPU (% of one core{}) |')
    if rows:
        print(f'\nThroughput, {size} frames x 3 cameras per platform at {args.rate:g} sets/s, '
              f'{args.duration:g} s replayed from saved frames; {machine_line()}\n')
        print(columns.format('platforms', ''))
        print('|---|---|---|---|---|---|---|')
        for mode, n, r in rows:
            print(table_row(mode, n, r))
    if proc_rows:
        print(f'\nPlatforms as processes, each process one platform\'s graph (detector -> '
              f'estimator -> IK, as `pipeline` per platform; frames replayed in it, no sim or '
              f'render), {size} frames x 3 cameras at {args.rate:g} sets/s, {args.duration:g} s '
              f'replayed, the processes measured over the same sets; fused and latency of all '
              f'platforms, CPU summed over the processes; {profile_note}; {machine_line()}\n')
        print(columns.format('processes', ', summed'))
        print('|---|---|---|---|---|---|---|')
        for mode, n, r in proc_rows:
            print(table_row(mode, n, r))
    return 0


def table_row(mode, n, r) -> str:
    lat = '-' if np.isnan(r['median']) else f'{r["median"]:.2f} / {r["p99"]:.2f}'
    return (f'| {mode} | {n} | {r["fused_per_s"]:.1f} | {r["fused"]} / {r["published"]} | '
            f'{r["dropped"]} | {lat} | {r["cpu_pct"]:.0f} |')


def combine(results: list[dict]) -> dict:
    """One row of several processes' results: counts, sets/s and CPU summed, latency pooled."""
    lat = [x for r in results for x in r['latencies_s']]
    med, p99 = stats_ms(lat)
    out = {k: sum(r[k] for r in results)
           for k in ('fused', 'dropped', 'published', 'fused_per_s', 'cpu_pct')}
    out.update(median=med, p99=p99, size=results[0]['size'],
               wall_s=max(r['wall_s'] for r in results))
    return out


if __name__ == '__main__':
    raise SystemExit(run('bench_throughput', main))
