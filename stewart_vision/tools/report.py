"""``report BAG --output DIR``: plots and a one-page summary of a recorded session.

Reads a rosbag2 bag (MCAP or SQLite storage, e.g. written by ``record``) with rosbags and
writes into DIR: legs.png, pose_error.png, detection.png, latency.png, rejections.png,
report.md and report.html (open it in a browser).
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog='report', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', help='the bag directory')
    parser.add_argument('--output', '-o', required=True, help='folder for the plots and summary')
    args = parser.parse_args(argv)
    from stewart_vision.viz.report import write_report
    from stewart_vision.viz.session import load_session
    try:
        session = load_session(args.bag)
    except ValueError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        return 2
    out = write_report(session, args.output)
    for key, value in out['summary']:
        print(f'{key}: {value}')
    print(f'wrote {len(out["plots"])} plots, {out["markdown"]} and {out["html"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
