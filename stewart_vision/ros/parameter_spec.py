"""Declarative parameter specs: one table per node, from which the ROS parameter descriptors,
the shipped YAML defaults and the tables of docs/parameters.md all follow (no rclpy here)."""

from __future__ import annotations

from dataclasses import dataclass

import yaml


@dataclass(frozen=True)
class Param:
    name: str
    default: object
    description: str
    choices: tuple = ()
    min_value: float | None = None
    max_value: float | None = None
    read_only: bool = True      # structural parameters; tuning knobs are dynamic
    unit: str = ''

    def check(self, value) -> str | None:
        """None if value is allowed, else a sentence saying what is allowed."""
        if self.choices and value not in self.choices:
            return f'{self.name} = {value!r} is not one of {list(self.choices)}'
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if self.min_value is not None and v < self.min_value:
                    return f'{self.name} = {value!r} is below its minimum {self.min_value}'
                if self.max_value is not None and v > self.max_value:
                    return f'{self.name} = {value!r} is above its maximum {self.max_value}'
        return None

    def allowed_text(self) -> str:
        if self.choices:
            return ' \\| '.join(str(c) for c in self.choices)
        lo = '' if self.min_value is None else f'>= {self.min_value:g}'
        hi = '' if self.max_value is None else f'<= {self.max_value:g}'
        return ', '.join(t for t in (lo, hi) if t)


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
