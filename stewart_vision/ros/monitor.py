"""Monitor: prints the pipeline's live status line once a second for any running pipeline
(frame rates, latency, leg lengths in mm, error against ground truth in simulation).

Where ros2cli is installed, ``ros2 topic echo /stewart/leg_lengths`` shows the raw messages.
"""

from __future__ import annotations

import time

from stewart_vision.ros.base_node import BaseNode
from stewart_vision.monitoring.live_status import LiveStatus
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.entry import run_node
from stewart_vision.ros import topics
from stewart_vision.ros.params import declare_parameters
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.node_specs import Param, cameras_param, check_camera_names

SPECS = (
    cameras_param('Cameras to count frames of'),
    Param('period_s', 1.0, 'Seconds between status lines', min_value=0.1, unit='s'),
)
SUMMARY = 'monitor: live status line of a running stewart_vision pipeline.'


class MonitorNode(BaseNode):
    def __init__(self, printer=print, **kwargs):
        super().__init__('monitor', namespace=kwargs.pop('namespace', '/stewart'), **kwargs)
        self.p = declare_parameters(self, SPECS)
        self.cameras = check_camera_names(self.p['cameras'])
        self.status = LiveStatus(tuple(self.cameras),
                                 sim_time=bool(self.get_parameter('use_sim_time').value))
        self.printer = printer
        for cam in self.cameras:
            # camera_info carries the image's header and is tiny: count frames with it.
            topics.subscribe(
                self, topics.CAMERA_INFO, f'{cam}/camera_info', SENSOR_QOS,
                lambda m, c=cam: self.status.on_frame(c, stamp_to_ns(m.header.stamp),
                                                      time.monotonic()))
        topics.subscribe(
            self, topics.LEGS, 'leg_lengths', RESULT_QOS,
            lambda legs: self.status.on_legs(stamp_to_ns(legs.header.stamp), legs.position,
                                             time.monotonic()))
        topics.subscribe(
            self, topics.LEGS, 'ground_truth/leg_lengths', RESULT_QOS,
            lambda legs: self.status.on_truth(stamp_to_ns(legs.header.stamp), legs.position))
        self.create_timer(self.p['period_s'], self._print)

    def _print(self) -> None:
        now = time.monotonic()
        self.status.on_clock(self.get_clock().now().nanoseconds * 1e-9, now)
        self.printer(self.status.line(now))


def main(args=None) -> int:
    return run_node(MonitorNode, SUMMARY, SPECS, args)


if __name__ == '__main__':
    raise SystemExit(main())
