"""Latency from a frame set's publish to the leg lengths, per stage (wall time), side by side
for the graph's delivery modes (benchmarks/graph_runner.py):

* ``dds``: nodes on executor threads in one process, DDS between them (the path before
  intra-process delivery);
* ``inprocess``: the same with intra-process delivery (what ``pipeline`` runs);
* ``processes``: each node its own process (stage rows need the nodes in the benchmark's
  process: only the end to end to leg_lengths received is measured there);

and with ``--foxglove`` each one-process mode once more, ``<mode>+foxglove``: with the viewer
beside the graph, as ``pipeline --foxglove`` runs it, and a Foxglove client in a process of
its own watching every channel (scene, images, series).

Frames are rendered once by the MuJoCo scene along a smooth trajectory (or replayed from
--frames-dir saved by benchmarks.bench_accuracy --save-frames), then published at --rate Hz. Each
mode runs in a fresh process, one after the other. DDS stays on loopback, in its own domain.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from benchmarks.common import add_results_args, run  # noqa: E402
from benchmarks.graph_runner import (MODES, finish_child, load_frames,  # noqa: E402
                                     render_frames, run_child, run_graph, stage_rows, stats_ms)

# Re-exported for the other benchmarks that replay frames.
__all__ = ['load_frames', 'render_frames', 'main']


def child(args) -> int:
    if args.frames_dir:
        platform, cameras, sets = load_frames(args.frames_dir)
    else:
        platform, cameras, sets = render_frames(args.render_sets, args.width, args.height,
                                                args.seed, args.rate)
    mode, _, extra = args.child.partition('+')
    res = run_graph(mode, platform, cameras, sets, args.rate, args.frames,
                    foxglove=extra == 'foxglove')
    rec = next(iter(res['ns'].values()))
    rows = {k: stats_ms(v) for k, v in stage_rows(rec).items()}
    h, w = sets[0][platform.cameras.names[0]].shape[:2]
    finish_child({'rows': rows, 'published': len(rec['published']),
                  'client_msgs': res['client_msgs'],
                  'received': len(rec['received']), 'size': f'{w}x{h}',
                  'cpu_pct': 100 * res['cpu_s'] / res['wall_s']})
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--frames', type=int, default=100, help='frame sets to publish')
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=960)
    parser.add_argument('--rate', type=float, default=30.0, help='frame sets per second')
    parser.add_argument('--mode', nargs='+', default=list(MODES), choices=MODES,
                        help='delivery modes to compare (each in a fresh process)')
    parser.add_argument('--frames-dir', default='',
                        help='replay frame sets saved by benchmarks.bench_accuracy --save-frames')
    parser.add_argument('--render-sets', type=int, default=20,
                        help='frame sets to render when no --frames-dir (replayed in a loop)')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--foxglove', action='store_true',
                        help='also run each one-process mode with the viewer beside the '
                             'graph (pipeline --foxglove) and a Foxglove client, in a process '
                             'of its own, watching every channel')
    parser.add_argument('--child', default='', help=argparse.SUPPRESS)
    add_results_args(parser)
    args = parser.parse_args(argv)
    if args.child:
        return child(args)

    from benchmarks.common import machine_line
    passthrough = ['--frames', str(args.frames), '--width', str(args.width), '--height',
                   str(args.height), '--rate', str(args.rate), '--seed', str(args.seed),
                   '--render-sets', str(args.render_sets)]
    if args.frames_dir:
        passthrough += ['--frames-dir', args.frames_dir]
    modes = []
    for m in args.mode:
        modes.append(m)
        if args.foxglove and m != 'processes':
            modes.append(f'{m}+foxglove')
    results = {m: run_child('benchmarks.bench_latency', ['--child', m, *passthrough])
               for m in modes}
    first = next(iter(results.values()))
    print(f'\nLatency, {first["size"]} frames x 3 cameras, {args.rate:g} sets/s, '
          f'{args.frames} sets per mode; {machine_line()}\n')
    print('| stage | ' + ' | '.join(f'{m} median / p99 ms' for m in results) + ' |')
    print('|---|' + '---|' * len(results))
    for row in first['rows']:
        cells = []
        for m in results:
            med, p99 = results[m]['rows'][row]
            cells.append('-' if np.isnan(med) else f'{med:.2f} / {p99:.2f}')
        print(f'| {row} | ' + ' | '.join(cells) + ' |')
    print('| sets reaching leg_lengths | ' + ' | '.join(
        f'{r["received"]} / {r["published"]}' for r in results.values()) + ' |')
    print('| CPU (% of one core) | ' + ' | '.join(
        f'{r["cpu_pct"]:.0f}' for r in results.values()) + ' |')
    if args.foxglove:
        print('| Foxglove client messages | ' + ' | '.join(
            str(r['client_msgs']) if '+foxglove' in m else '-' for m, r in results.items())
            + ' |')
    # Exit 1 only when a mode delivers nothing (a broken graph); how many sets get through is
    # what the table reports, not a pass mark (speed is judged from the table, not CI's code).
    ok = all(r['received'] > 0 for r in results.values())
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(run('bench_latency', main))
