"""compile_kernels: compile (or load from the cache) every numba kernel the nodes use, with the
signatures they use at run time, so that the first start of a node does not (run it after
``colcon build`` or an install; dev/bootstrap.sh runs it). Prints one line per kernel group
with its time, then where the cache is (see docs/kernels.md).

Exit codes: 0 compiled or loaded; 1 a kernel failed to compile; 2 usage error. With
``--check``: 0 when the cache is warm for this version, 1 when a start would compile.
"""

from __future__ import annotations

import argparse
import sys
import time

PROG = 'compile_kernels'
# group: (module with its warm_up, module with its kernels)
WARM_UPS = {'detector': ('stewart_vision.detection.detector',
                         'stewart_vision.detection.edge_kernels'),
            'estimator': ('stewart_vision.estimation.multiview_kernels',
                          'stewart_vision.estimation.multiview_kernels')}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Compile (or load from the cache) the detector and estimator '
        'kernels for this CPU, so that the nodes start without compiling. The cache: '
        '$STEWART_VISION_CACHE_DIR, else $XDG_CACHE_HOME/stewart_vision, else '
        '~/.cache/stewart_vision, in <version>-<cpu>/numba; a NUMBA_CACHE_DIR you set wins.')
    p.add_argument('--check', action='store_true',
                   help='compile nothing: exit 0 when every group is cached, 1 otherwise')
    p.add_argument('--if-needed', action='store_true',
                   help='print nothing and compile nothing when every group is cached')
    return p


def cache_stats(module) -> tuple[int, int]:
    """(signatures loaded from the cache, signatures compiled) over the module's kernels (the
    top-level calls: a kernel called only from kernels is compiled into its callers)."""
    hits = misses = 0
    for value in vars(module).values():
        stats = getattr(value, 'stats', None)
        if stats is not None and hasattr(stats, 'cache_hits'):
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
    return hits, misses


def _cold_groups():
    from stewart_vision import kernel_cache
    return [g for g in kernel_cache.GROUPS
            if not kernel_cache.is_warm(g, kernel_cache.group_files(g))]


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from stewart_vision import kernel_cache      # sets NUMBA_CACHE_DIR (before numba)
    assert set(WARM_UPS) == set(kernel_cache.GROUPS)
    cold = _cold_groups()
    if args.check:
        print(f'cold: {" ".join(cold)}' if cold else 'warm', flush=True)
        return 1 if cold else 0
    if args.if_needed and not cold:
        return 0
    if cold:
        seconds = sum(kernel_cache.GROUPS[g][2] for g in cold)
        print(f'compiling the {" and ".join(cold)} kernels for this CPU (about {seconds:.0f} s,'
              ' once per version)', flush=True)
    import importlib
    for group, (warm_module, kernel_module) in WARM_UPS.items():
        t0 = time.perf_counter()
        try:
            importlib.import_module(warm_module).warm_up()
        except Exception as exc:  # noqa: BLE001 - a numba error: say which group
            print(f'{PROG}: error: the {group} kernels failed to compile: '
                  f'{type(exc).__name__}: {exc}', file=sys.stderr)
            return 1
        hits, misses = cache_stats(importlib.import_module(kernel_module))
        how = (f'compiled {misses} signatures' if misses else
               f'loaded {hits} signatures from the cache')
        print(f'{group} kernels: {how} in {time.perf_counter() - t0:.1f} s', flush=True)
    where = kernel_cache.configure() or "numba's default (__pycache__ beside the sources)"
    print(f'kernel cache: {where}', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
