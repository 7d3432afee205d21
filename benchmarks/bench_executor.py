"""What one executor wake costs each node, with rclpy's default QoS event handlers on every
endpoint (stock rclpy) and without them (``stewart_vision.ros.base_node.BaseNode``).

rclpy's SingleThreadedExecutor rebuilds its wait set from every entity of its node on each
wake, in Python; each default event handler is one more waitable in it. A guard condition is
triggered and the node's executor spun once, ``--wakes`` times per node (the callback does
nothing), so the table is the executor's own CPU cost of one delivery to that node. The graph
wakes the detector about six times per frame set (three images, three camera_info), the
estimator three to six times, the IK node once.

    python -m benchmarks.bench_executor --wakes 500
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from benchmarks.common import add_results_args, machine_line, run  # noqa: E402


def wake_ms(node, wakes: int) -> tuple[float, float]:
    """(median, p90) ms of trigger + spin_once over ``wakes`` wakes, in blocks of 50: the
    thread's CPU time, so other load on the machine does not count."""
    from rclpy.executors import SingleThreadedExecutor
    count = [0]
    guard = node.create_guard_condition(lambda: count.__setitem__(0, count[0] + 1))
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    per = []
    try:
        for _ in range(max(1, wakes // 50)):
            t0 = time.thread_time()
            for _ in range(50):
                guard.trigger()
                ex.spin_once(timeout_sec=1.0)
            per.append((time.thread_time() - t0) / 50 * 1e3)
    finally:
        ex.shutdown()
        node.destroy_guard_condition(guard)
    if count[0] < 0.9 * 50 * len(per):
        raise SystemExit(f'{node.get_name()}: only {count[0]} wakes delivered')
    return float(np.median(per)), float(np.percentile(per, 90))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--wakes', type=int, default=500)
    add_results_args(parser)
    args = parser.parse_args(argv)
    import rclpy
    from stewart_vision.ros.inverse_kinematics import InverseKinematicsNode
    from stewart_vision.ros.marker_detector import MarkerDetectorNode
    from stewart_vision.ros.pose_estimator import PoseEstimatorNode
    rclpy.init()
    rows = []
    try:
        for cls in (MarkerDetectorNode, PoseEstimatorNode, InverseKinematicsNode):
            cells = {}
            for stock in (True, False):
                os.environ['STEWART_VISION_EVENT_HANDLERS'] = '1' if stock else '0'
                node = cls(namespace='/bench_executor_stock' if stock else '/bench_executor')
                name = node.get_name()
                cells[stock] = (len(list(node.waitables)), *wake_ms(node, args.wakes))
                node.destroy_node()
            rows.append((name, cells[True], cells[False]))
    finally:
        os.environ.pop('STEWART_VISION_EVENT_HANDLERS', None)
        rclpy.try_shutdown()
    print(f'\nOne executor wake per node (CPU time), {args.wakes} wakes; {machine_line()}\n')
    print('| node | waitables stock / BaseNode | wake median ms, stock | wake median ms, '
          'BaseNode | p90 ms stock / BaseNode | ratio |')
    print('|---|---|---|---|---|---|')
    for name, (wa, ma, pa), (wb, mb, pb) in rows:
        print(f'| {name} | {wa} / {wb} | {ma:.3f} | {mb:.3f} | {pa:.3f} / {pb:.3f} | '
              f'{ma / mb:.1f}x |')
    return 0


if __name__ == '__main__':
    sys.exit(run('bench_executor', main))
