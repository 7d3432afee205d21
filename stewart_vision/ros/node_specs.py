"""What every node's parameters are, with no rclpy: the declarative spec (:class:`Param`), the
parameters several nodes share, each node's table (``all_specs``) and what is generated from
them, config/pipeline.yaml and the tables of docs/parameters.md (``python -m
stewart_vision.ros.node_specs --write`` regenerates both). A parameter that sets a field of a
core config takes its default, range, description and unit from the field's declaration
(:meth:`Param.of`, :mod:`stewart_vision.ranges`). Declaring them on a node, and updating them at
run time, is :mod:`stewart_vision.ros.params`."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
from dataclasses import InitVar, dataclass

import yaml

from stewart_vision.geometry.platform import Platform, load_platform
from stewart_vision.ranges import Range, declared


@dataclass(frozen=True)
class Param:
    """One parameter: ``min_value``/``max_value`` give an inclusive ``range``; ``field`` is the
    (config class, field name) a parameter made by :meth:`of` sets."""
    name: str
    default: object
    description: str
    choices: tuple = ()
    min_value: InitVar[float | None] = None
    max_value: InitVar[float | None] = None
    read_only: bool = True      # structural parameters; tuning knobs are dynamic
    unit: str = ''
    range: Range | None = None
    field: tuple | None = None

    def __post_init__(self, min_value, max_value):
        if min_value is not None or max_value is not None:
            if self.range is not None:
                raise ValueError(f'{self.name}: give range or min_value/max_value, not both')
            integer = isinstance(self.default, int) and not isinstance(self.default, bool)
            object.__setattr__(self, 'range', Range(ge=min_value, le=max_value,
                                                    integer=integer))

    @classmethod
    def of(cls, config, field: str, name: str | None = None, read_only: bool = True,
           **overrides) -> Param:
        """The parameter ``name`` (default: the field's name) that sets ``field`` of the
        dataclass ``config``: its default, range, description and unit are the field's."""
        decl = declared(config, field)
        default = next(f.default for f in dataclasses.fields(config) if f.name == field)
        kwargs = dict(default=default, description=decl.doc, unit=decl.unit,
                      range=decl.range, read_only=read_only, field=(config, field))
        kwargs.update(overrides)
        return cls(name or field, **kwargs)

    def check(self, value) -> str | None:
        """None if value is allowed (its choices; a number, or each element of a list, not NaN
        and inside the range), else a sentence saying what is allowed."""
        if self.choices and value not in self.choices:
            return f'{self.name} = {value!r} is not one of {list(self.choices)}'
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if isinstance(v, float) and math.isnan(v):
                return f'{self.name} = {value!r} contains NaN; give finite numbers'
        if self.range is None:
            return None
        for v in values:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                problem = self.range.problem(v)
                if problem:
                    return f'{self.name} = {value!r} {problem}'
        return None

    def allowed_text(self) -> str:
        if self.choices:
            return ' \\| '.join(str(c) for c in self.choices)
        return self.range.text() if self.range is not None else ''


# --- parameters several nodes declare -----------------------------------------------------------
PLATFORM_FILE = Param('platform_file', '', 'Platform description YAML; empty: the shipped '
                      'platform.yaml')
# The shipped description's camera names, the default of every node's `cameras`.
DEFAULT_CAMERAS = load_platform().cameras.names


def cameras_param(description: str) -> Param:
    return Param('cameras', DEFAULT_CAMERAS, description)


def check_camera_names(names, platform: Platform | None = None, exact: bool = False) -> tuple:
    """The camera names as a tuple; ValueError (one line, what is allowed) for an empty list,
    duplicates, or names the platform description does not have (with ``exact``: all of them,
    in its A, B, C order)."""
    names = tuple(str(n) for n in names)
    if not names or any(not n for n in names):
        raise ValueError(f'cameras must name at least one camera, got {list(names)}')
    if len(set(names)) != len(names):
        raise ValueError(f'cameras lists a camera twice: {list(names)}')
    if platform is not None:
        known = platform.cameras.names
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f'cameras {unknown} are not in the platform description '
                             f'{platform.source} (its cameras.names are {list(known)})')
        if exact and names != tuple(known):
            raise ValueError(f'cameras must be the platform\'s cameras for A, B, C in order, '
                             f'{list(known)}; got {list(names)}')
    return names


# --- what is generated from the specs -----------------------------------------------------------
def defaults_yaml(node_specs: dict[str, tuple[Param, ...]], namespace: str = '/**') -> str:
    """A ROS 2 --params-file YAML with every parameter at its default, keyed ``/**/<node>``
    so that it applies under any namespace (a second platform in /stewart_2 uses it too)."""
    doc = {}
    for node, specs in node_specs.items():
        params: dict = {}
        for p in specs:
            d = params
            *groups, leaf = p.name.split('.')
            for g in groups:
                d = d.setdefault(g, {})
            d[leaf] = list(p.default) if isinstance(p.default, tuple) else p.default
        doc[f'{namespace}/{node}'] = {'ros__parameters': params}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def markdown_table(specs: tuple[Param, ...]) -> str:
    rows = ['| parameter | default | allowed | meaning |', '|---|---|---|---|']
    for p in specs:
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        unit = f' ({p.unit})' if p.unit else ''
        dyn = '' if p.read_only else ' *Dynamic.*'
        rows.append(f'| `{p.name}` | `{default!r}` | {p.allowed_text()} | '
                    f'{p.description}{unit}.{dyn} |')
    return '\n'.join(rows)


def all_specs() -> dict:
    from stewart_vision.ros import (camera, inverse_kinematics, leg_controller, marker_detector,
                                    monitor, pose_estimator, sim, viewer)
    return {'sim': sim.SPECS, 'camera_a': camera.SPECS,
            'marker_detector': marker_detector.SPECS, 'pose_estimator': pose_estimator.SPECS,
            'inverse_kinematics': inverse_kinematics.SPECS, 'leg_controller': leg_controller.SPECS,
            'monitor': monitor.SPECS, 'viewer': viewer.SPECS}


def pipeline_yaml() -> str:
    specs = all_specs()
    camera = specs.pop('camera_a')
    from stewart_vision.ros.sim import pipeline_specs
    specs.pop('sim')
    ordered = {'sim': pipeline_specs()}      # the pipeline's defaults (lockstep on)
    for name in ('camera_a', 'camera_b', 'camera_c'):
        ordered[name] = tuple(p if p.name != 'camera_name' else dataclasses.replace(
            p, default=name) for p in camera)
    ordered.update(specs)
    header = ('# Parameters of every node of the pipeline, at their defaults. Generated from the\n'
              '# nodes\' specs by `python -m stewart_vision.ros.node_specs --write`; edit a\n'
              '# copy and pass it with `--ros-args --params-file <file>`.\n')
    return header + defaults_yaml(ordered)


# The page whose tables are generated, relative to the repository root.
PARAMETERS_PAGE = os.path.join('docs', 'parameters.md')


def parameter_tables() -> str:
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
