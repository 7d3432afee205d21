"""Every node's parameter spec, by node name: the source of config/pipeline.yaml and of the
parameter tables in docs/parameters.md (``python -m stewart_vision.ros.node_specs --write``
regenerates both)."""

from __future__ import annotations

import argparse
import os
import re
import sys


def all_specs() -> dict:
    from stewart_vision.ros import (camera, inverse_kinematics, leg_controller, marker_detector,
                                    monitor, pose_estimator, sim, viewer)
    return {'sim': sim.SPECS, 'camera_a': camera.SPECS,
            'marker_detector': marker_detector.SPECS, 'pose_estimator': pose_estimator.SPECS,
            'inverse_kinematics': inverse_kinematics.SPECS, 'leg_controller': leg_controller.SPECS,
            'monitor': monitor.SPECS, 'viewer': viewer.SPECS}


def pipeline_yaml() -> str:
    from stewart_vision.ros.parameter_spec import defaults_yaml
    specs = all_specs()
    camera = specs.pop('camera_a')
    from stewart_vision.ros.sim import pipeline_specs
    specs.pop('sim')
    ordered = {'sim': pipeline_specs()}      # the pipeline's defaults (lockstep on)
    for name in ('camera_a', 'camera_b', 'camera_c'):
        ordered[name] = tuple(p if p.name != 'camera_name' else p.__class__(
            **{**p.__dict__, 'default': name}) for p in camera)
    ordered.update(specs)
    header = ('# Parameters of every node of the pipeline, at their defaults. Generated from the\n'
              '# nodes\' specs by `python -m stewart_vision.ros.node_specs --write`; edit a\n'
              '# copy and pass it with `--ros-args --params-file <file>`.\n')
    return header + defaults_yaml(ordered)


# The page whose tables are generated, relative to the repository root.
PARAMETERS_PAGE = os.path.join('docs', 'parameters.md')


def parameter_tables() -> str:
    from stewart_vision.ros.parameter_spec import markdown_table
    out = []
    for node, specs in all_specs().items():
        title = 'camera_a / camera_b / camera_c' if node == 'camera_a' else node
        out.append(f'#### `{title}`\n\n{markdown_table(specs)}\n')
    return '\n'.join(out)


BEGIN, END = '<!-- parameters:begin -->', '<!-- parameters:end -->'


def with_tables(text: str) -> str:
    """``text`` with the block between the parameters markers replaced by the current tables."""
    block = f'{BEGIN}\n{parameter_tables()}{END}'
    return re.sub(re.escape(BEGIN) + '.*?' + re.escape(END), lambda _: block, text,
                  flags=re.S)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--write', action='store_true', help='rewrite the files in place')
    args = parser.parse_args(argv)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    yaml_path, page_path = (os.path.join(root, 'config', 'pipeline.yaml'),
                            os.path.join(root, PARAMETERS_PAGE))
    if not args.write:
        sys.stdout.write(pipeline_yaml())
        return 0
    with open(yaml_path, 'w', encoding='utf-8') as f:
        f.write(pipeline_yaml())
    if os.path.exists(page_path):
        with open(page_path, encoding='utf-8') as f:
            text = f.read()
        with open(page_path, 'w', encoding='utf-8') as f:
            f.write(with_tables(text))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
