"""``ros2 run stewart_vision pipeline``: sim, three cameras, detector, estimator and IK in one
process (each node on its own executor thread), printing a status line once a second.

Every node is also its own executable, so they can run on different machines. Node
parameters come from their specs' defaults, ``--ros-args --params-file config/pipeline.yaml``
and ``-p name:=value`` (a plain ``-p`` applies to every node that has that parameter).

A second platform: ``pipeline --ros-args -r __ns:=/stewart_2 --params-file
config/pipeline.yaml``; the file's ``/**/<node>`` keys apply under any namespace and the
remapped namespace gets its own clock, ``/stewart_2/clock`` (entry.clock_remap_args). The
transport profile is loaded first (entry.prepare). Ctrl-C / SIGTERM stop it with exit code 0;
a node thread that dies with an error stops it with exit code 1.
"""

from __future__ import annotations

import argparse
import sys
import time

from stewart_vision.ros.entry import start, stopping
from stewart_vision.ros.spinning import NodeThreads    # imports rclpy only when used

USAGE = '''usage: pipeline [--duration S] [--closed-loop] [--no-sim] [--quiet]
                [--foxglove [--foxglove-port N]] [--ros-args ...]

  --duration S    stop after S wall-clock seconds (default: run until Ctrl-C)
  --closed-loop   also run leg_controller, and the sim in command mode: the platform holds
                  the controller's target with the vision leg lengths as its only feedback
  --no-sim        real cameras: no sim node, no sim time (set backend:=v4l2 and each
                  camera's camera_info_file / extrinsics_file in a params file)
  --quiet         no status line
  --foxglove      also run the viewer: a Foxglove WebSocket on ws://127.0.0.1:8765 (3-D scene,
                  images, plots), platform_markers and transforms for RViz
  --foxglove-port N   its port (default 8765)

The sim runs in lockstep with the cameras (every frame rendered; sim time as fast as the
renders allow, the status line says the real-time factor); -p lockstep:=false keeps sim time
to wall time.
'''


def parse(argv):
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    parser = argparse.ArgumentParser(prog='pipeline', usage=USAGE, add_help=False)
    parser.add_argument('-h', '--help', action='store_true')
    parser.add_argument('--duration', type=float, default=0.0)
    parser.add_argument('--closed-loop', action='store_true')
    parser.add_argument('--no-sim', action='store_true')
    parser.add_argument('--quiet', action='store_true')
    parser.add_argument('--foxglove', action='store_true')
    parser.add_argument('--foxglove-port', type=int, default=8765)
    return parser.parse_args(user)


def pipeline_platform_file(context=None, overrides=()) -> str:
    """The platform description the whole pipeline uses: ``platform_file`` from the overrides,
    ``-p platform_file:=...`` or a params file (``/**:`` or ``/**/pipeline:``), else ''."""
    given = [p.value for p in overrides if p.name == 'platform_file']
    if given:
        return given[-1]
    from rclpy.node import Node
    probe = Node('pipeline', namespace='/stewart', context=context)
    try:
        return probe.declare_parameter('platform_file', '').value
    finally:
        probe.destroy_node()


def cameras_jpeg_quality(camera_params) -> int:
    """The ``detector.jpeg_quality`` that the cameras' parameters (one {name: value} per
    camera) call for: the simulated cameras' ``mujoco.jpeg_quality`` when every camera is a
    ``mujoco`` one with ``mujoco.encoding`` mjpeg at one quality, else 0."""
    qualities = {int(p['mujoco.jpeg_quality']) if p.get('backend') == 'mujoco' and
                 p.get('mujoco.encoding') == 'mjpeg' else 0 for p in camera_params}
    return qualities.pop() if len(qualities) == 1 else 0


def build_nodes(opts, printer=print, context=None, overrides=()) -> list:
    """The pipeline's nodes. ``overrides`` (rclpy Parameters) go to every node; a node uses
    those it declares."""
    from stewart_vision.ros.camera import CameraNode
    from stewart_vision.ros.leg_controller import LegControllerNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode, specs_with_jpeg_quality
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.monitor import MonitorNode
    from stewart_vision.ros.sim import SimNode, pipeline_specs
    from stewart_vision.geometry.platform import load_platform
    from rclpy.parameter import Parameter

    platform_file = pipeline_platform_file(context, overrides)
    common = list(overrides) + [Parameter('platform_file', value=platform_file)]
    sim_time = common + ([] if opts.no_sim else [Parameter('use_sim_time', value=True)])
    nodes = []
    if not opts.no_sim:
        mode = [Parameter('mode', value='command')] if opts.closed_loop else []
        # lockstep on unless a parameter says otherwise (sim.PIPELINE_DEFAULTS).
        nodes.append(SimNode(specs=pipeline_specs(), context=context,
                             parameter_overrides=common + mode))
    for name in load_platform(platform_file or None).cameras.names:
        nodes.append(CameraNode(camera_name=name, context=context, parameter_overrides=[
            *sim_time, Parameter('camera_name', value=name)]))
    # simulated MJPEG webcams: the detector's default is their compression (a told one stands)
    quality = cameras_jpeg_quality([n.p for n in nodes if isinstance(n, CameraNode)])
    nodes.append(MarkerDetectorNode(specs=specs_with_jpeg_quality(quality), context=context,
                                    parameter_overrides=sim_time))
    for factory in (PoseEstimatorNode, InverseKinematicsNode) + (
            (LegControllerNode,) if opts.closed_loop else ()):
        nodes.append(factory(context=context, parameter_overrides=sim_time))
    if getattr(opts, 'foxglove', False):
        from stewart_vision.ros.viewer import ViewerNode
        nodes.append(ViewerNode(context=context, parameter_overrides=sim_time + [
            Parameter('foxglove_port', value=int(getattr(opts, 'foxglove_port', 8765)))]))
    if not opts.quiet:
        nodes.append(MonitorNode(printer=printer, context=context, parameter_overrides=sim_time))
    return nodes


def main(args=None) -> int:
    try:
        return _main(args)
    except KeyboardInterrupt:       # Ctrl-C before rclpy's signal handler was installed
        import rclpy
        rclpy.try_shutdown()
        return 0


def _main(args=None) -> int:
    argv = list(args if args is not None else sys.argv)
    try:
        opts = parse(argv)
    except SystemExit:
        return 2
    if opts.help:
        print(USAGE)
        return 0
    if start(argv) is None:
        return 2
    import rclpy
    spin = None
    try:
        spin = NodeThreads(build_nodes(opts, printer=lambda line: print(line, flush=True)))
        end = time.monotonic() + opts.duration if opts.duration > 0 else float('inf')
        while time.monotonic() < end and rclpy.ok() and spin.alive():
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    except ValueError as exc:
        if not stopping():
            print(f'[ERROR] {exc}', file=sys.stderr)
            return 2
    except Exception:  # noqa: BLE001 - what rclpy raises while a signal shuts it down
        if not stopping():
            raise
    finally:
        if spin is not None:
            spin.stop()
        rclpy.try_shutdown()
    return 1 if spin is not None and spin.errors else 0


if __name__ == '__main__':
    raise SystemExit(main())
