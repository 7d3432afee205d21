"""Node parameters from the declarative specs: descriptors, validation, dynamic updates."""

from __future__ import annotations

from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)

from stewart_vision.ros.parameter_spec import Param


class ParameterError(ValueError):
    """A parameter value that is not allowed; the node refuses to start."""


def declare_parameters(node: Node, specs: tuple[Param, ...]) -> dict:
    """Declare every spec with a descriptor; return {name: value}; raise ParameterError."""
    values = {}
    for p in specs:
        desc = ParameterDescriptor(description=p.description + (f' [{p.unit}]' if p.unit else ''),
                                   read_only=p.read_only)
        if p.choices:
            desc.additional_constraints = f'one of {list(p.choices)}'
        is_num = isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
        if is_num and (p.min_value is not None or p.max_value is not None):
            lo = -1e300 if p.min_value is None else p.min_value
            hi = 1e300 if p.max_value is None else p.max_value
            if isinstance(p.default, int):
                desc.integer_range = [IntegerRange(from_value=int(max(lo, -2**62)),
                                                   to_value=int(min(hi, 2**62)), step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                                to_value=float(hi), step=0.0)]
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        try:
            value = node.declare_parameter(p.name, default, desc).value
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types for bad overrides
            raise ParameterError(f'parameter {p.name}: {exc}') from None
        problem = p.check(value)
        if problem:
            raise ParameterError(f'{problem} ({p.description})')
        values[p.name] = value
    return values


def on_dynamic_update(specs: tuple[Param, ...], apply):
    """A set-parameters callback that checks dynamic values against their specs."""
    by_name = {p.name: p for p in specs}

    def callback(params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            spec = by_name.get(prm.name)
            problem = spec.check(prm.value) if spec else None
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        apply({prm.name: prm.value for prm in params})
        return SetParametersResult(successful=True)
    return callback
