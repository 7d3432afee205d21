"""Spinning helpers for node tests, the command line of a package module, a header's stamp,
what to show of a process's output when it failed."""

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


def exit_report(text: str, tail: int = 1500) -> str:
    """What to show of a failed process's output: from a fatal error on (faulthandler's dump
    of every thread, which a short tail cuts off), else the last ``tail`` characters."""
    fatal = text.find('Fatal Python error')
    return text[fatal:fatal + 8000] if fatal >= 0 else text[-tail:]
