"""The Jazzy-style entry point shared by every node's executable, and its --help."""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from stewart_vision.ros.parameter_spec import Param, markdown_table


def print_help(summary: str, specs: tuple[Param, ...]) -> None:
    print(summary)
    print('\nUsage: ros2 run stewart_vision <executable> [--ros-args -p name:=value ...'
          ' --params-file FILE]\n\nParameters:')
    print(markdown_table(specs))


def wants_help(argv) -> bool:
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return '-h' in user or '--help' in user


def run_node(node_factory, summary: str, specs: tuple[Param, ...], args=None) -> int:
    """Jazzy entry point: init, build the node before try, spin, shut down cleanly.

    ``--help`` prints the summary and parameter table. A ParameterError (or ValueError) while
    building the node is one clear error line and exit code 2, not a traceback.
    """
    argv = list(args if args is not None else sys.argv)
    if wants_help(argv):
        print_help(summary, specs)
        return 0
    rclpy.init(args=argv)
    try:
        node = node_factory()
    except ValueError as exc:
        print(f'[ERROR] {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
