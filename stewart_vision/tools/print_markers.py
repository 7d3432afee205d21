"""print_markers: a true-scale printable sheet (PNG, optionally PDF) of the three markers.

Exit codes: 0 written; 2 usage error (bad option, unwritable output, bad platform file).
"""

from __future__ import annotations

import argparse
import os
import sys

PROG = 'print_markers'


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Write a printable true-scale sheet of the platform markers '
        '(squares in the configured colour, crop marks, 100 mm scale bar). Print at 100 %%.')
    p.add_argument('-o', '--output', default='.',
                   help='PNG file or folder (default: ./stewart_markers_<side>mm_<dpi>dpi.png)')
    p.add_argument('--dpi', type=float, default=300.0, help='PNG resolution (dots per inch)')
    p.add_argument('--pdf', help='also write this vector PDF')
    p.add_argument('--page', choices=('a4', 'letter'), default='a4')
    p.add_argument('--platform', help='platform description YAML (default: the shipped one)')
    p.add_argument('--linear', action='store_true',
                   help='print marker.rgb as is instead of its sRGB encoding')
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from stewart_vision.detection.marker_sheet import default_png_name, marker_sheet
    from stewart_vision.geometry.platform import load_platform

    def fail(message):
        print(f'{PROG}: error: {message}', file=sys.stderr)
        return 2

    try:
        platform = load_platform(args.platform)
    except ValueError as exc:
        return fail(str(exc))
    png = args.output
    if os.path.isdir(png):
        png = os.path.join(png, default_png_name(platform.marker_side_m * 1000, args.dpi))
    for path in (png, args.pdf):
        if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            return fail(f'folder of {path!r} does not exist')
    try:
        marker_sheet(platform, png, args.dpi, args.pdf, args.page, srgb=not args.linear)
    except ValueError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f'cannot write: {exc}')
    side = platform.marker_side_m * 1000
    print(f'wrote {png} ({side:g} mm squares, {round(side / 25.4 * args.dpi)} px at '
          f'{args.dpi:g} dpi)' + (f' and {args.pdf}' if args.pdf else '')
          + '; print at 100 % and check the 100 mm bar with a ruler')
    return 0


if __name__ == '__main__':
    sys.exit(main())
