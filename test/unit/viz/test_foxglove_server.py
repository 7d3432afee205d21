"""The view's Foxglove server and series (stewart_vision.viz.foxglove_server,
foxglove_scene.legs_row / latency_row): the server listens on loopback on the port asked
for, a taken port is one clear error, nothing is watched without a client, and the series
rows hold the values in the units their schemas name."""

import socket

import numpy as np
import pytest

from stewart_vision.viz.foxglove_scene import LATENCY_SCHEMA, LEGS_SCHEMA, latency_row, legs_row
from stewart_vision.viz.foxglove_server import FoxgloveServer


def test_the_legs_row_is_in_mm_and_fractions_of_the_stroke():
    legs = np.array([0.0, 0.05, 0.1, 0.025, 0.075, 0.11])
    row = legs_row(2_500_000_000, legs, legs - 0.001, (0.0, 0.1))
    assert set(row) == set(LEGS_SCHEMA['properties'])
    assert row['stamp'] == 2.5
    np.testing.assert_allclose(row['extension_mm'], [0, 50, 100, 25, 75, 110])
    np.testing.assert_allclose(row['stroke_use'], [0, 0.5, 1, 0.25, 0.75, 1.1])
    np.testing.assert_allclose(row['error_mm'], [1.0] * 6)
    assert legs_row(0, legs, None, (0.0, 0.1))['error_mm'] is None


def test_the_latency_row_is_in_ms():
    row = latency_row(1_000_000_000, 0.0125, {'camera_a': 30.0})
    assert set(row) == set(LATENCY_SCHEMA['properties'])
    assert row == {'stamp': 1.0, 'latency_ms': 12.5, 'fps': {'camera_a': 30.0}}
    assert latency_row(0, None, {})['latency_ms'] is None


def _json_type(value) -> str:
    if value is None:
        return 'null'
    for kind, types in (('boolean', bool), ('number', (int, float)), ('string', str),
                        ('array', list), ('object', dict)):
        if isinstance(value, types):
            return kind
    raise TypeError(value)


def test_every_row_value_has_a_type_its_schema_allows():
    """A Foxglove client checks the rows against the advertised JSON schemas: a null where
    the schema says number is a type error there."""
    legs = [0.0, 0.05, 0.1, 0.025, 0.075, 0.11]
    rows = [(LEGS_SCHEMA, legs_row(0, legs, legs, (0.0, 0.1))),
            (LEGS_SCHEMA, legs_row(0, legs, None, (0.0, 0.1))),
            (LATENCY_SCHEMA, latency_row(0, 0.0125, {'camera_a': 30.0})),
            (LATENCY_SCHEMA, latency_row(0, None, {}))]
    for schema, row in rows:
        for name, value in row.items():
            allowed = schema['properties'][name]['type']
            allowed = [allowed] if isinstance(allowed, str) else allowed
            assert _json_type(value) in allowed, (name, value, allowed)


def test_the_server_serves_on_loopback_and_a_taken_port_is_one_clear_error():
    server = FoxgloveServer(['camera_a', 'camera_b'], port=0)
    try:
        assert server.port > 0 and server.url == f'ws://127.0.0.1:{server.port}'
        assert not (server.watching_scene() or server.watching_tf() or server.watching_legs()
                    or server.watching_latency() or server.watching_image('camera_a'))
        server.log_legs(legs_row(0, np.zeros(6), None, (0.0, 0.1)), 0)   # nobody: no error
        with socket.create_connection(('127.0.0.1', server.port), timeout=5):
            pass
        with pytest.raises(ValueError, match=f'cannot serve Foxglove on 127.0.0.1:{server.port}'):
            FoxgloveServer(['camera_a'], port=server.port)
    finally:
        server.stop()
