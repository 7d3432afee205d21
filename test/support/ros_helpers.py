"""Spinning helpers for node tests, the command line of a package module, a header's stamp."""

import sys

from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.spinning import NodeThreads


class Spinner(NodeThreads):
    """Spins each node on its own executor thread (as the pipeline does) until stopped."""

    def __init__(self, context, nodes):
        super().__init__(nodes, context)


def module(name, *args):
    """The command that runs ``stewart_vision.ros.<name>`` with ``args``."""
    return [sys.executable, '-m', f'stewart_vision.ros.{name}', *args]


def stamp_ns(header) -> int:
    return stamp_to_ns(header.stamp)
