"""A top view of the platform, drawn from its description (matplotlib, Agg).

Base and upper joints at the home pose, legs 1-6 numbered at their lower joints, A, B, C, the
markers with their turn, each camera's footprint on the marker plane with its image-up
direction, and the base frame's axes (z out of the page). ``python -m
stewart_vision.viz.figure docs/platform.png`` writes the README's figure.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.geometry.platform import LEG_TO_UPPER_JOINT, UPPER_JOINT_NAMES, Platform
from stewart_vision.geometry.platform import load_platform

PAIR_COLOURS = ('#d62728', '#1f77b4', '#2ca02c')      # legs of A, B, C
SIZE_IN, DPI = 7.0, 100


def figure_layout(platform: Platform) -> dict:
    """What the figure draws where (base frame x, y in m, at the home pose): per leg (1..6)
    its lower joint, upper joint and the position of its number; per upper joint its
    position; per camera its footprint corners and the end of its image-up arrow."""
    home = platform.home_pose
    upper = home.transform(platform.upper_joints_plate)
    legs = {}
    for i in range(6):
        lower = platform.lower_joints_base[i]
        radial = lower[:2] / np.linalg.norm(lower[:2])
        legs[i + 1] = {'lower': lower[:2].copy(), 'upper': upper[LEG_TO_UPPER_JOINT[i], :2],
                       'label': lower[:2] + 0.03 * radial}
    cams = {}
    centres = home.transform(platform.marker_centres_plate())
    for (name, cam), centre in zip(nominal_cameras(platform, 640, 480).items(), centres):
        depth = cam.pose.inverse().transform(centre[None])[0, 2]
        px = np.array([[0, 0], [cam.width, 0], [cam.width, cam.height], [0, cam.height],
                       [cam.width / 2, 0]], dtype=float)
        rays = np.linalg.solve(cam.k, np.column_stack([px, np.ones(5)]).T).T * depth
        pts = cam.pose.transform(rays)[:, :2]
        cams[name] = {'footprint': pts[:4], 'up': pts[4], 'centre': cam.pose.position[:2]}
    return {'legs': legs, 'upper_joints': dict(zip(UPPER_JOINT_NAMES, upper[:, :2])),
            'cameras': cams}


def draw_platform(platform: Platform, path: str) -> dict:
    """Write the top view to ``path`` (PNG, 700x700 px); returns :func:`figure_layout`."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon

    layout = figure_layout(platform)
    fig = Figure(figsize=(SIZE_IN, SIZE_IN), dpi=DPI)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.9))
    ax.set_aspect('equal')
    ax.axis('off')
    rb = float(np.linalg.norm(platform.lower_joints_base[0, :2]))
    ax.add_patch(Circle((0, 0), rb, fill=False, ls='--', lw=0.8, color='0.5'))
    ax.add_patch(Circle((0, 0), platform.plate_radius_m, color='0.85', zorder=0))
    for n, leg in layout['legs'].items():
        colour = PAIR_COLOURS[LEG_TO_UPPER_JOINT[n - 1]]
        (x0, y0), (x1, y1) = leg['lower'], leg['upper']
        ax.plot([x0, x1], [y0, y1], color=colour, lw=2.0, zorder=2)
        ax.plot(x0, y0, 'o', color='0.2', ms=6, zorder=3)
        ax.text(*leg['label'], str(n), ha='center', va='center', fontsize=13,
                fontweight='bold', color='white', zorder=4,
                bbox={'boxstyle': 'circle,pad=0.25', 'fc': colour, 'ec': 'none'})
    corners = platform.marker_corners_base(platform.home_pose)
    for name, xy in layout['upper_joints'].items():
        index = UPPER_JOINT_NAMES.index(name)
        ax.add_patch(Polygon(corners[index][:, :2], closed=True, color='#3cb44b', alpha=0.9,
                             zorder=3))
        ax.plot(*xy, 'o', color='black', ms=5, zorder=4)
        radial = xy / np.linalg.norm(xy)
        ax.text(*(xy - 0.045 * radial), name, ha='center', va='center', fontsize=15,
                fontweight='bold', zorder=4)
        # The turn: the marker's edge direction against the radial line through its joint.
        edge = platform.marker_rotations_plate()[index][:2, 0]
        for direction, style in ((radial, ':'), (edge, '-')):
            ax.plot(*np.array([xy, xy + 0.04 * direction]).T, style, color='black', lw=1.4,
                    zorder=6)
    turn = np.degrees(platform.marker_yaw_rad)
    for name, cam in layout['cameras'].items():
        ax.add_patch(Polygon(cam['footprint'], closed=True, fill=False, ec='#ff8c00', lw=1.0,
                             ls='--', alpha=0.8, zorder=5))
        start = cam['centre'] + 0.05 * (cam['up'] - cam['centre']) / np.linalg.norm(
            cam['up'] - cam['centre'])
        ax.annotate('', xy=cam['up'], xytext=start, zorder=5,
                    arrowprops={'arrowstyle': '->', 'color': '#ff8c00', 'lw': 1.2})
        out = cam['up'] + 0.02 * cam['up'] / np.linalg.norm(cam['up'])
        ax.text(*out, f'{name}\n(image up)', ha='center', va='center', fontsize=9,
                color='#b35900', zorder=5)
    for d, label, colour in (((1, 0), 'x', '#d62728'), ((0, 1), 'y', '#2ca02c')):
        ax.annotate('', xy=(0.07 * d[0], 0.07 * d[1]), xytext=(0, 0), zorder=6,
                    arrowprops={'arrowstyle': '-|>', 'color': colour, 'lw': 1.8})
        ax.text(0.08 * d[0] + 0.004, 0.08 * d[1] + 0.004, label, color=colour, fontsize=12,
                fontweight='bold')
    lim = rb + 0.08
    ax.plot(0, 0, 'o', mfc='white', mec='#1f3fbf', ms=9, mew=1.5, zorder=6)
    ax.plot(0, 0, '.', color='#1f3fbf', ms=4, zorder=7)
    ax.text(-0.012, -0.018, 'z (up)', color='#1f3fbf', fontsize=10, ha='right')
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.text(-lim + 0.01, -lim + 0.01, 'dashed orange: each camera\'s view on the marker plane',
            fontsize=9, color='#b35900')
    fig.suptitle('Platform seen from above, home pose (base_link: x right, y up, z out of page)'
                 f'\nlegs 1,2 at A; 3,4 at B; 5,6 at C; markers turned {turn:.0f}° '
                 '(solid) against the radial line (dotted)', fontsize=10.5)
    fig.savefig(path, format='png', metadata={'Software': None})
    return layout


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('output', help='PNG to write (the README\'s is docs/platform.png)')
    parser.add_argument('--platform-file', default='', help='platform description YAML')
    args = parser.parse_args(argv)
    draw_platform(load_platform(args.platform_file or None), args.output)
    return 0


if __name__ == '__main__':
    sys.exit(main())
