"""The Jazzy-style entry point shared by every node's executable, and its --help.

Before ``rclpy.init`` every executable (``run_node`` and ``pipeline``) does four things:

* loads the shipped Fast DDS transport profile (``transport.apply_transport_profile``: unless
  the user set FASTRTPS_DEFAULT_PROFILES_FILE; it must precede the first DDS participant);
* pins the C allocator's thresholds so frame-sized buffers are reused
  (``transport.reuse_frame_memory``: unless the user set glibc's MALLOC_* variables);
* checks each ``--params-file``: a missing, unreadable, malformed or empty file is one error
  line and exit code 2 (an empty file is refused: it would silently apply nothing);
* gives a remapped namespace its own clock (``clock_remap_args``): with ``-r __ns:=/stewart_2``
  the sim publishes, and every node's sim-time TimeSource reads, ``/stewart_2/clock``, so a
  second platform's clock never jumps the first one's back.

Ctrl-C, SIGINT and SIGTERM end a node with exit code 0 and no traceback.
"""

from __future__ import annotations

import signal
import sys

from stewart_vision.ros.node_specs import Param, markdown_table
from stewart_vision.ros.transport import apply_transport_profile, reuse_frame_memory


def print_help(summary: str, specs: tuple[Param, ...]) -> None:
    print(summary)
    print('\nUsage: ros2 run stewart_vision <executable> [--ros-args -p name:=value ...'
          ' --params-file FILE]\n\nParameters:')
    print(markdown_table(specs))


def wants_help(argv) -> bool:
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    return '-h' in user or '--help' in user


def _ros_args(argv) -> list[str]:
    return list(argv[argv.index('--ros-args') + 1:]) if '--ros-args' in argv else []


def params_files(argv) -> list[str]:
    """The files given with ``--params-file`` after ``--ros-args``."""
    ros = _ros_args(argv)
    return [v for flag, v in zip(ros, ros[1:]) if flag == '--params-file']


def params_file_problem(path: str) -> str | None:
    """None when ``path`` is a ROS 2 params file with at least one ``ros__parameters`` block,
    else one line saying what is wrong with it."""
    import yaml
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except OSError as exc:
        return f'cannot read params file {path!r}: {exc.strerror}'
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        what = getattr(exc, 'problem', None) or 'not YAML'
        return f'params file {path!r} is not YAML{where}: {what}'
    if doc is None or doc == {}:
        return (f'params file {path!r} is empty, so it would set nothing: give '
                '"/**/<node>: ros__parameters:" blocks (see config/pipeline.yaml) or leave '
                '--params-file out')
    if not isinstance(doc, dict):
        return f'params file {path!r} is not a mapping of node names to ros__parameters'
    for key, block in doc.items():
        if not isinstance(block, dict) or 'ros__parameters' not in block:
            return (f'params file {path!r}: {key!r} has no ros__parameters block (expected '
                    '"/**/<node>: ros__parameters: {name: value}")')
    return None


def remapped_namespace(argv) -> str | None:
    """The namespace given with ``-r __ns:=NS`` (or ``--remap``) after ``--ros-args``."""
    ros = _ros_args(argv)
    found = None
    for flag, value in zip(ros, ros[1:]):
        if flag in ('-r', '--remap') and value.startswith('__ns:='):
            found = value.split(':=', 1)[1]
    return found


def clock_remap_args(argv) -> list[str]:
    """argv plus ``-r /clock:=<ns>/clock`` when the namespace is remapped and /clock is not
    already: one clock per platform (a global remap, so it applies to the sim's /clock
    publisher and to the TimeSource subscription of every node of the process)."""
    argv = list(argv)
    ns = remapped_namespace(argv)
    if not ns or ns == '/':
        return argv
    ros = _ros_args(argv)
    if any(v.startswith(('/clock:=', 'clock:=')) for v in ros):
        return argv
    if '--ros-args' not in argv:
        argv.append('--ros-args')
    return argv + ['-r', f'/clock:={ns.rstrip("/")}/clock']


_ROS_STARTED = False


def _on_sigint(signum, frame) -> None:
    """Python's SIGINT handler. Before rclpy.init a Ctrl-C stops the process as usual
    (KeyboardInterrupt); afterwards rclpy's own handler, which runs first and then calls this
    one, has already shut the context down, so every spin returns: raising KeyboardInterrupt
    as well would land in whatever Python code runs at that instant (a __del__, an executor's
    wake-up) and print an 'Exception ignored' traceback."""
    if not _ROS_STARTED:
        raise KeyboardInterrupt


def prepare(argv) -> tuple[list[str] | None, str | None]:
    """What every executable does before rclpy.init: (argv to init with, or None, and the
    one-line error). Sets the transport profile in this process's environment, the allocator's
    thresholds (reuse_frame_memory) and the SIGINT handler (see _on_sigint)."""
    global _ROS_STARTED
    _ROS_STARTED = False
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    apply_transport_profile()
    reuse_frame_memory()
    for path in params_files(argv):
        problem = params_file_problem(path)
        if problem:
            return None, problem
    return clock_remap_args(argv), None


def init(argv) -> str | None:
    """rclpy.init with the prepared argv; a one-line error instead of RCLError's traceback."""
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    global _ROS_STARTED
    try:
        rclpy.init(args=argv)
    except RCLError as exc:
        return ' '.join(str(exc).split(', at ')[0].split())
    _ROS_STARTED = True
    return None


def start(argv) -> list[str] | None:
    """prepare() and init(): the argv ROS was started with, or None after printing the one
    error line (the caller exits 2)."""
    argv, problem = prepare(argv)
    problem = problem or init(argv)
    if problem:
        print(f'[ERROR] {problem}', file=sys.stderr)
        return None
    return argv


def stopping() -> bool:
    """True once the default context is shut down (a signal arrived, or rclpy.shutdown)."""
    import rclpy
    return not rclpy.ok()


def run_node(node_factory, summary: str, specs: tuple[Param, ...], args=None) -> int:
    """Jazzy entry point: init, build the node, spin, shut down cleanly.

    ``--help`` prints the summary and parameter table. A bad params file, a ParameterError
    (or ValueError) while building the node is one clear error line and exit code 2, not a
    traceback. SIGINT/SIGTERM (rclpy's handlers shut the context down) end it with 0.
    """
    try:
        return _run_node(node_factory, summary, specs, args)
    except KeyboardInterrupt:       # Ctrl-C before rclpy's signal handler was installed
        import rclpy
        rclpy.try_shutdown()
        return 0


def _run_node(node_factory, summary: str, specs: tuple[Param, ...], args=None) -> int:
    argv = list(args if args is not None else sys.argv)
    if wants_help(argv):
        print_help(summary, specs)
        return 0
    argv = start(argv)
    if argv is None:
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    node = None
    code = 0
    try:
        # The executor is made before the node: a signal that arrives during the node's (long)
        # start-up then finds it whole (an executor half-built on a context that a signal shut
        # down prints an 'Exception ignored' traceback when it is collected).
        executor = SingleThreadedExecutor()
        node = node_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        if not stopping():
            print(f'[ERROR] {exc}', file=sys.stderr)
            code = 2
    except Exception:  # noqa: BLE001 - what rclpy raises while a signal shuts it down
        if not stopping():
            raise
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
        rclpy.try_shutdown()
    return code
