"""The motion bandwidth of free-running cameras: bench_sync's rows (a) and (b) over a grid of
camera rates and trajectory speeds.

Each cell is one :func:`benchmarks.bench_sync.bench` run: the demo trajectory's frequencies
times the cell's speed, inside its fraction of the envelope (0.32 unless the cell says), for
``--duration`` s, three cameras at the cell's rate with the phases of ``--seed``. It gives (b)
free-running, compensated, against (a) triggered, synchronised: legs RMS / max of (b) (mm), (b)
over (a), and the capture periods with a leg length. The first four sets of a run only fill
the motion window, so a 4 s run gives at most 90 % at 10 Hz and 96.7 % at 30 Hz.

A cell is **within the bandwidth** where (b) <= 1.5 x (a) and at least 95 % of the sets after
the first four give leg lengths; past it, a set is either refused or published further off, and
the table says how far. Cells are ``RATE@SPEED`` or ``RATE@SPEED/FRACTION``:

    python -m benchmarks.bench_bandwidth                              # the documented grid
    python -m benchmarks.bench_bandwidth --sizes 320x240 --cells 10@1 30@6 --duration 2   # CI
"""

from __future__ import annotations

import argparse
import math

from benchmarks.bench_sync import bench, trajectory_stats
from benchmarks.common import add_results_args, machine_line, run
from stewart_vision.geometry.platform import load_platform

FRACTION = 0.32          # of the envelope: the fastest speed (x6) stays inside the strokes
FILLING_SETS = 4         # sets that only fill the motion window at the start of a run
MAX_RATIO = 1.5          # (b) over (a) within the bandwidth
MIN_SETS = 0.95          # of the sets after the filling ones
# x6 at 0.225 is the trajectory of issue 20 (components up to 1 Hz, 50 mm/s), x6 at 0.32 a
# faster one (71 mm/s).
GRID = {
    (640, 480): ['10@1', '10@2', '10@3', '10@4', '10@6/0.225', '10@6',
                 '30@2', '30@4', '30@6/0.225', '30@6', '60@6/0.225', '60@6'],
    (1280, 960): ['10@1', '10@2', '10@3', '10@4', '30@4', '30@6/0.225', '30@6'],
}


def parse_cell(text: str) -> tuple[float, float, float]:
    """'RATE@SPEED[/FRACTION]' -> (rate, speed, fraction); ValueError with the form."""
    try:
        rate, rest = text.split('@')
        speed, _, fraction = rest.partition('/')
        cell = float(rate), float(speed), float(fraction or FRACTION)
    except ValueError:
        raise ValueError(f'cell {text!r}: RATE@SPEED or RATE@SPEED/FRACTION, e.g. 30@6/0.225')
    if not all(math.isfinite(v) and v > 0 for v in cell):
        raise ValueError(f'cell {text!r}: rate, speed and fraction must be finite and > 0')
    return cell


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H); ValueError with the form."""
    parts = text.split('x')
    if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise ValueError(f'size {text!r}: WxH, e.g. 640x480')
    return int(parts[0]), int(parts[1])


def within(a: dict, b: dict, periods: int) -> bool:
    """Whether (b) is within the bandwidth against (a) (module doc)."""
    published = round(b['sets_pct'] * periods / 100)
    return (b['legs_rms_mm'] <= MAX_RATIO * a['legs_rms_mm']
            and published >= MIN_SETS * (periods - FILLING_SETS))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sizes', default='',
                    help='WxH,... (default: 640x480 and 1280x960, each with its grid)')
    ap.add_argument('--cells', nargs='+', default=None,
                    help='RATE@SPEED[/FRACTION] cells for every size (default: the grid)')
    ap.add_argument('--duration', type=float, default=4.0, help='seconds of camera time')
    ap.add_argument('--seed', type=int, default=1, help='picks the cameras\' phases')
    add_results_args(ap)
    args = ap.parse_args(argv)
    try:
        sizes = [parse_size(s) for s in args.sizes.split(',') if s] or list(GRID)
        grid = {size: [parse_cell(c) for c in (args.cells or GRID.get(size, GRID[(640, 480)]))]
                for size in sizes}
    except ValueError as exc:
        ap.error(str(exc))
    platform = load_platform()
    trajectories = sorted({(s, f) for cells in grid.values() for _, s, f in cells})
    stats = {t: trajectory_stats(platform, *t) for t in trajectories}
    # A trajectory's fastest component, peak speed and name, as the last table's cells.
    words = {t: f'{f_max:.2f} Hz | {v * 1e3:.0f} mm/s | x{t[0]:g} at {t[1]:g}'
             for t, (_, f_max, v) in stats.items()}
    print(f'Machine: {machine_line()}')
    print('The trajectories (the demo trajectory\'s frequencies times the speed, inside the '
          'fraction of the envelope):\n')
    print('| trajectory | components | peak linear speed |')
    print('|---|---|---|')
    for (speed, fraction), (f_min, f_max, v) in stats.items():
        print(f'| x{speed:g} at {fraction:g} | {f_min:.2f}-{f_max:.2f} Hz | {v * 1e3:.0f} mm/s |')
    print(f'\n(b) free-running, compensated, against (a) triggered, synchronised, '
          f'{args.duration:g} s per cell, seed {args.seed}: (b) legs RMS / max (mm), (b) over '
          '(a), sets with legs; * within the bandwidth:\n')
    head = [f'x{s:g} at {f:g}' for s, f in trajectories]
    print('| size, camera rate | ' + ' | '.join(head) + ' | (a) legs RMS (mm) |')
    print('|---' * (len(head) + 2) + '|')
    supported = []
    for (w, h), cells in grid.items():
        for rate in sorted({r for r, _, _ in cells}):
            texts, refs, best = [], [], ''
            for speed, fraction in trajectories:
                if (rate, speed, fraction) not in cells:
                    texts.append('')
                    continue
                out = bench(w, h, args.duration, rate, args.seed, (), speed, fraction)
                a = out['rows']['(a) triggered, synchronised']
                b = out['rows']['(b) free-running, compensated']
                periods = int(args.duration * rate)
                if a['sets_pct'] > 0:
                    refs.append(a['legs_rms_mm'])
                ok = within(a, b, periods)
                if b['sets_pct'] == 0:
                    texts.append('none: 0 %')
                else:
                    ratio = (f'{b["legs_rms_mm"] / a["legs_rms_mm"]:.2f}x' if a['sets_pct']
                             else 'no (a)')
                    texts.append(f'{b["legs_rms_mm"]:.4f} / {b["legs_max_mm"]:.3f} ({ratio}), '
                                 f'{b["sets_pct"]:.1f} %' + (' *' if ok else ''))
                if ok:
                    best = words[speed, fraction]
            ref = f'{min(refs):.4f}-{max(refs):.4f}' if refs else 'none'
            print(f'| {w}x{h}, {rate:g} Hz | ' + ' | '.join(texts) + f' | {ref} |', flush=True)
            supported.append((f'{w}x{h}, {rate:g} Hz', best or 'none | | none of these'))
    print(f'\nThe fastest cell within the bandwidth ((b) <= {MAX_RATIO:g} x (a), >= '
          f'{MIN_SETS * 100:.0f} % of the sets after the first {FILLING_SETS}):\n')
    print('| size, camera rate | fastest component | peak speed | cell |')
    print('|---|---|---|---|')
    for row, best in supported:
        print(f'| {row} | {best} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(run('bench_bandwidth', main))
