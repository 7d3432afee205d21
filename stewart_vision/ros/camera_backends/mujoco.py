"""Backend ``mujoco``: renders the simulated platform (stewart_vision.sim.source.MujocoSource),
event-driven. With ``mujoco.trigger: sync`` at each ground-truth pose the sim publishes
(``ground_truth/pose``, the sim's frame trigger: the three cameras share stamps); with
``free_running`` at its own capture times ``mujoco.phase_s + k / rate_hz``
(+- ``mujoco.jitter_s``) of sim time, showing the plate at that instant (interpolated in the
sim's per-tick ``ground_truth/pose_tick``), as a webcam would, optionally through a rolling
shutter (``mujoco.readout_s``, ``mujoco.exposure_s``: each row at its own instant). A capture
(or trigger) a frame period behind the sim clock is dropped, so a slow camera never falls
further behind.
"""

from __future__ import annotations

from geometry_msgs.msg import PoseStamped

from stewart_vision.camera.sources import CameraSourceError
from stewart_vision.monitoring.stream_rate import DropCounter
from stewart_vision.ros.conversions import msg_to_pose, ns_to_stamp, stamp_to_ns
from stewart_vision.ros.node_specs import Param
from stewart_vision.ros.sim import TICK_QOS
from stewart_vision.sim.interpolation import FreeRunningClock, PoseHistory
from stewart_vision.sim.source import MujocoSource
from stewart_vision.sim.webcam import ENCODINGS, RollingShutter

SPECS = (
    Param('mujoco.trigger', 'sync', 'sync: a frame at every sim frame trigger (shared stamps); '
          'free_running: frames at this camera\'s own times on sim time',
          choices=('sync', 'free_running')),
    Param('mujoco.phase_s', 0.0, 'free_running: capture times are phase_s + k / rate_hz',
          min_value=0.0, max_value=10.0, unit='s'),
    Param('mujoco.jitter_s', 0.0, 'free_running: each capture time moves by a uniform random '
          'offset within +-jitter_s', min_value=0.0, max_value=0.1, unit='s'),
    Param('mujoco.supersample', 1, 'Render this many times larger and average down '
          '(pixel-area integration)', min_value=1, max_value=4),
    Param('mujoco.encoding', 'rgb8', 'The colour format of the simulated webcam: rgb8 (as '
          'rendered), yuyv (4:2:2 chroma) or mjpeg (JPEG at jpeg_quality, 4:2:0 chroma); '
          'published as rgb8, as a driver decodes it', choices=ENCODINGS),
    Param('mujoco.jpeg_quality', 80, 'encoding mjpeg: JPEG quality', min_value=1,
          max_value=100),
    Param('mujoco.readout_s', 0.0, 'free_running: a rolling shutter, the time from the first '
          'row\'s exposure to the last row\'s (the stamp marks the first row); 0: a global '
          'shutter', min_value=0.0, max_value=0.5, unit='s'),
    Param('mujoco.exposure_s', 0.0, 'free_running: each row integrates the scene over this '
          'long, centred on its instant', min_value=0.0, max_value=0.5, unit='s'),
    Param('mujoco.distortion', (0.0, 0.0, 0.0, 0.0, 0.0), 'Render through a plumb_bob lens '
          '(k1, k2, p1, p2, k3); camera_info carries the same coefficients'),
)


class MujocoBackend:
    def __init__(self, node):
        p = node.p
        self.node = node
        if len(p['mujoco.distortion']) != 5:
            raise ValueError('mujoco.distortion needs five plumb_bob coefficients k1 k2 p1 p2 '
                             'k3')
        try:
            self.source = MujocoSource(node.platform, node.name, p['width'], p['height'],
                                       p['mujoco.supersample'], p['mujoco.distortion'],
                                       encoding=p['mujoco.encoding'],
                                       jpeg_quality=p['mujoco.jpeg_quality'])
        except CameraSourceError as exc:
            raise ValueError(f'{node.name}: {exc}') from None
        self.camera = self.source.camera_info()
        self.triggers = DropCounter()               # sync: the frame triggers' stamps
        self.shutter = None
        if p['mujoco.readout_s'] or p['mujoco.exposure_s']:
            if p['mujoco.trigger'] != 'free_running':
                raise ValueError('mujoco.readout_s and mujoco.exposure_s need mujoco.trigger '
                                 'free_running (the rows are rendered from the sim\'s per-tick '
                                 'states)')
            self.shutter = RollingShutter(p['height'], p['mujoco.readout_s'],
                                          p['mujoco.exposure_s'])
        # A capture is rendered once the ticks cover its last row's exposure.
        self.span_ns = 0 if self.shutter is None else int(self.shutter.offsets_s[-1] * 1e9)
        if p['mujoco.trigger'] == 'free_running':
            self.free_run = FreeRunningClock(p['rate_hz'], p['mujoco.phase_s'],
                                             p['mujoco.jitter_s'], seed=node.name)
            self.scene = PoseHistory()
            node.create_subscription(PoseStamped, 'ground_truth/pose_tick', self._on_tick,
                                     TICK_QOS)
        else:
            # Every trigger, so that the period is known and a late camera skips the queued
            # ones rather than rendering the oldest.
            node.create_subscription(PoseStamped, 'ground_truth/pose', self._on_scene_state,
                                     TICK_QOS)

    def _on_scene_state(self, msg: PoseStamped) -> None:
        """Triggered: the plate state of each frame trigger is rendered; a trigger a frame
        period behind the clock is dropped, so a slow camera catches up with the newest."""
        node = self.node
        stamp = stamp_to_ns(msg.header.stamp)
        node.drop(self.triggers.add(stamp))         # triggers that never reached this camera
        if node.late(stamp, self.triggers.period.period_ns):
            node.drop()
            return
        self._render(msg_to_pose(msg.pose), msg.header.stamp)

    def _on_tick(self, msg: PoseStamped) -> None:
        """Free-running: the newest capture time the ticks now cover is rendered at the plate
        state interpolated there. Earlier ones the camera missed, and one more than a frame
        period behind the clock (ticks that queued while it rendered), are dropped, as a busy
        camera drops them: it never falls further behind."""
        node = self.node
        stamp = stamp_to_ns(msg.header.stamp)
        if not self.scene.add(stamp, msg_to_pose(msg.pose)):
            self.free_run.reset()           # sim restart: time went back
        dropped = self.free_run.dropped
        due = self.free_run.due(stamp - self.span_ns, self.scene.oldest_ns)
        if due is not None and node.late(due + self.span_ns, self.free_run.period_ns):
            self.free_run.drop()
            due = None
        node.drop(self.free_run.dropped - dropped)
        if due is None:
            return
        if self.shutter is None:
            pose = self.scene.at(due)
        else:
            pose = [self.scene.at(due + int(round(off * 1e9))) for off in self.shutter.offsets_s]
            pose = None if any(p is None for p in pose) else pose
        if pose is None:
            return
        self._render(pose, ns_to_stamp(due))

    def _render(self, pose, stamp) -> None:
        """Render the plate at ``pose`` (a list of poses at the shutter's offsets for a rolling
        shutter) and publish it with ``stamp``."""
        try:
            image = (self.source.render(pose) if self.shutter is None else
                     self.source.render_rolling(pose, self.shutter))
        except ValueError as exc:
            self.node.get_logger().error(f'cannot render {self.node.name}: {exc}',
                                         throttle_duration_sec=5.0)
            return
        self.node.publish(image, stamp)

    def close(self) -> None:
        self.source.close()
