"""A node parameter that sets a core config field has the field's declared range, and nothing
else: its descriptor carries that range, and a value just inside or just outside each bound is
accepted or refused alike by the config's validate(), by a running node (SetParametersResult),
by a node being built (ParameterError) and by its executable (exit 2, one error line)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest
from rclpy.parameter import Parameter

from stewart_vision.control.leg_controller import LegControllerConfig
from stewart_vision.detection.config import DetectorConfig
from stewart_vision.estimation.frame_sync import SyncConfig
from stewart_vision.estimation.motion import MotionConfig
from stewart_vision.estimation.multiview import MultiviewConfig
from stewart_vision.ranges import Range, declared, declared_fields
from stewart_vision.ros.node_specs import Param, all_specs
from stewart_vision.ros.params import ParameterError, descriptor

from repo_paths import ROOT

# The core configs whose fields nodes set, and the node that sets each.
CONFIGS = {DetectorConfig: 'marker_detector', MultiviewConfig: 'pose_estimator',
           SyncConfig: 'pose_estimator', MotionConfig: 'pose_estimator',
           LegControllerConfig: 'leg_controller'}
BACKED = [(node, p) for node, specs in all_specs().items() for p in specs if p.field]


def node_class(node: str):
    from stewart_vision.ros.leg_controller import LegControllerNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    return {'marker_detector': MarkerDetectorNode, 'pose_estimator': PoseEstimatorNode,
            'leg_controller': LegControllerNode}[node]


def probes(r: Range) -> list[tuple[object, bool]]:
    """(value, allowed) at each bound: the bound itself and the next value past it (a step
    well beyond rclpy's 1e-6 relative tolerance for floats)."""
    def step(b):
        return 1 if r.integer else 1e-3 * max(1.0, abs(b))
    out = []
    if r.ge is not None:
        out += [(r.ge, True), (r.ge - step(r.ge), False)]
    if r.gt is not None:
        out += [(r.gt, False), (r.gt + step(r.gt), True)]
    if r.le is not None:
        out += [(r.le, True), (r.le + step(r.le), False)]
    if r.lt is not None:
        out += [(r.lt, False), (r.lt - step(r.lt), True)]
    return [(int(v) if r.integer else float(v), ok) for v, ok in out]


def ids(pairs):
    return [f'{node}:{p.name}' for node, p in pairs]


def test_every_ranged_field_a_node_sets_comes_from_its_declaration():
    """A node parameter named as a ranged config field is made from the field (Param.of), so
    no node writes a config's range again."""
    covered = {p.field for _, p in BACKED}
    for config, node in CONFIGS.items():
        names = {p.name.rsplit('.', 1)[-1]: p for p in all_specs()[node]}
        for field in declared_fields(config):
            if field in names:
                assert names[field].field == (config, field), \
                    f'{node}: {names[field].name} must be Param.of({config.__name__}, {field!r})'
        assert any(c is config for c, _ in covered), config


@pytest.mark.parametrize('node, p', BACKED, ids=ids(BACKED))
def test_the_descriptor_has_the_fields_range(node, p):
    config, field = p.field
    decl = declared(config, field)
    assert p.range == decl.range and p.unit == decl.unit and p.description == decl.doc
    assert p.default == next(f.default for f in dataclasses.fields(config) if f.name == field)
    desc = descriptor(p)
    ranges = desc.integer_range if decl.range.integer else desc.floating_point_range
    assert len(ranges) == 1 and not (desc.integer_range and desc.floating_point_range)
    lo = -1e300 if decl.range.low is None else decl.range.low
    hi = 1e300 if decl.range.high is None else decl.range.high
    if decl.range.integer:
        lo, hi = max(lo, -2**62), min(hi, 2**62)
    assert (ranges[0].from_value, ranges[0].to_value) == (lo, hi)
    if decl.range.gt is not None or decl.range.lt is not None:
        assert decl.range.text() in desc.additional_constraints


@pytest.mark.parametrize('node, p', BACKED, ids=ids(BACKED))
def test_validate_and_the_spec_agree_at_every_bound(node, p):
    config, field = p.field
    cases = probes(p.range)
    assert cases, f'{p.name} declares no bound'
    for value, ok in cases:
        candidate = dataclasses.replace(config(), **{field: value})
        if ok:
            candidate.validate()
            assert p.check(value) is None, (p.name, value)
        else:
            with pytest.raises(ValueError, match=field):
                candidate.validate()
            assert p.check(value), (p.name, value)


NODES = sorted({node for node, _ in BACKED})


@pytest.mark.parametrize('node', NODES)
def test_a_node_accepts_and_refuses_at_the_same_bounds(ros_context, node):
    """At start-up every backed parameter, dynamic or not; at run time the dynamic ones."""
    cls = node_class(node)
    for p in [p for n, p in BACKED if n == node]:
        for value, ok in probes(p.range):
            override = [Parameter(p.name, value=value)]
            if ok:
                built = cls(context=ros_context, parameter_overrides=override)
                assert built.p[p.name] == value
                built.destroy_node()
            else:
                with pytest.raises(ParameterError, match=p.name):
                    cls(context=ros_context, parameter_overrides=override)
        if p.read_only:
            continue
        running = cls(context=ros_context)
        try:
            for value, ok in probes(p.range):
                before = running.p[p.name]
                result = running.set_parameters([Parameter(p.name, value=value)])[0]
                assert result.successful == ok, (p.name, value, result.reason)
                assert running.p[p.name] == (value if ok else before)
                if not ok:
                    assert result.reason
        finally:
            running.destroy_node()


@pytest.mark.parametrize('node', NODES)
def test_an_executable_given_a_value_past_a_bound_exits_2_with_one_line(node):
    p = next(p for n, p in BACKED if n == node)
    value, _ = next(c for c in probes(p.range) if not c[1])
    proc = subprocess.run([sys.executable, '-m', f'stewart_vision.ros.{node}', '--ros-args',
                           '-p', f'{p.name}:={value!r}'], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err[-800:])
    assert 'Traceback' not in err + proc.stdout
    lines = [ln for ln in err.splitlines() if ln.startswith('[ERROR]')]
    assert len(lines) == 1 and p.name in lines[0], err[-800:]


def test_a_spec_with_min_and_max_has_an_inclusive_range():
    p = Param('n', 3, 'count', min_value=1, max_value=5)
    assert p.range == Range(ge=1, le=5, integer=True)
    assert p.check(1) is None and p.check(0) and p.allowed_text() == '>= 1, <= 5'
    with pytest.raises(ValueError):
        Param('n', 3, 'count', min_value=1, range=Range(ge=1))
