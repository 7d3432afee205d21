"""Declaring a node's parameters (specs in :mod:`stewart_vision.ros.node_specs`) and updating
them at run time.

One validation path for every node: a value is checked against its descriptor and its spec
(range, choices, a finite number), then the whole candidate set against the core's own
``validate()``, and only then applied; a refused update is
``SetParametersResult(successful=False, reason=...)`` and leaves the node exactly as it was.
"""

from __future__ import annotations

from typing import Callable

from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)

from stewart_vision.ros.node_specs import Param


class ParameterError(ValueError):
    """A parameter value that is not allowed; the node refuses to start."""


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS descriptor of a spec: description (and unit), read_only, choices as
    additional_constraints, the range as an IntegerRange or FloatingPointRange (closed: an
    exclusive bound is the range's end, refused by the spec's check, and named in
    additional_constraints)."""
    desc = ParameterDescriptor(description=p.description + (f' [{p.unit}]' if p.unit else ''),
                               read_only=p.read_only)
    if p.choices:
        desc.additional_constraints = f'one of {list(p.choices)}'
    r = p.range
    is_num = isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
    if is_num and r is not None and (r.low is not None or r.high is not None):
        lo = -1e300 if r.low is None else r.low
        hi = 1e300 if r.high is None else r.high
        if isinstance(p.default, int):
            desc.integer_range = [IntegerRange(from_value=int(max(lo, -2**62)),
                                               to_value=int(min(hi, 2**62)), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
        if r.gt is not None or r.lt is not None:
            desc.additional_constraints = r.text()
    return desc


def declare_parameters(node: Node, specs: tuple[Param, ...]) -> dict:
    """Declare every spec with its descriptor; return {name: value}; raise ParameterError."""
    values = {}
    for p in specs:
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        try:
            value = node.declare_parameter(p.name, default, descriptor(p)).value
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types for bad overrides
            raise ParameterError(f'parameter {p.name}: {exc}') from None
        if value is None and isinstance(p.default, tuple):
            value = []          # rclpy gives None for an empty list override (``x:=[]``)
        problem = p.check(value)
        if problem:
            raise ParameterError(f'{problem} ({p.description})')
        values[p.name] = value
    return values


def refuse_renamed(node: Node, renamed: dict[str, str]) -> None:
    """Raise ParameterError naming the new name when a parameter was given (``-p``, a params
    file, overrides) under a name it no longer has: a renamed parameter would otherwise be
    ignored without a word. The old name is declared only for the look and undeclared."""
    for old, new in renamed.items():
        if node.has_parameter(old):
            continue
        value = node.declare_parameter(old, None, ParameterDescriptor(dynamic_typing=True)).value
        node.undeclare_parameter(old)
        if value is not None:
            raise ParameterError(f'parameter {old} is now {new} (given: {old}:={value!r}); '
                                 f'rename it, e.g. -p {new}:=..., or {new.split(".")[0]}: '
                                 f'{{{new.split(".", 1)[1]}: ...}} in a params file')


def on_dynamic_update(specs: tuple[Param, ...], values: dict,
                      apply: Callable[[dict], None],
                      validate: Callable[[dict], None] | None = None):
    """A set-parameters callback: validate, then apply, or refuse with a reason.

    ``values`` is the node's current {name: value} (updated only after a successful apply);
    ``validate(candidate)`` raises ValueError for a candidate set the core cannot use (e.g.
    ``DetectorConfig.validate``); ``apply(candidate)`` builds the new state and swaps it in
    (a ValueError from it is a refusal too, so it must assign only after building). Nothing
    is changed when the update is refused.
    """
    by_name = {p.name: p for p in specs}

    def callback(params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for prm in params:
            spec = by_name.get(prm.name)
            if spec is None:
                continue        # a parameter that is not ours (use_sim_time, ...)
            value = prm.value
            if value is None and isinstance(spec.default, tuple):
                value = []
            problem = spec.check(value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
            changes[prm.name] = value
        if not changes:
            return SetParametersResult(successful=True)
        candidate = {**values, **changes}
        try:
            if validate is not None:
                validate(candidate)
            apply(candidate)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        values.update(changes)
        return SetParametersResult(successful=True)
    return callback
