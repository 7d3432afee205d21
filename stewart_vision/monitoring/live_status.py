"""The once-a-second status line of the pipeline and the monitor (no rclpy).

Frame rate per camera, end-to-end latency (wall time from the moment the last camera of a frame
set published to the moment its leg lengths arrived), leg lengths in mm and, in simulation,
their error against ground truth.

On sim time (``sim_time=True``) the frame rates are counted in sim time, from the frames'
stamps (``fps (sim time)``: a lockstep sim gives exactly its frame rate however slowly the
cameras render), and the line adds the real-time factor of the clock (``real time x0.62``:
sim seconds per wall second, from :meth:`on_clock`). The latency is always wall time.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class LiveStatus:
    def __init__(self, cameras: tuple[str, ...], window_s: float = 2.0, sim_time: bool = False):
        self.cameras = tuple(cameras)
        self.window_s = window_s
        self.sim_time = sim_time
        self._frames = {c: deque() for c in self.cameras}     # wall times
        self._stamps = {c: deque() for c in self.cameras}     # (stamp ns, wall time)
        self._clock: deque = deque()                           # (wall s, clock s)
        self._set_wall: dict[int, float] = {}                 # stamp -> wall of last camera
        self._latency = deque(maxlen=200)
        self._truth: dict[int, np.ndarray] = {}
        self._errors = deque(maxlen=200)
        self.legs_m: np.ndarray | None = None
        self.legs_stamp: int | None = None
        self.legs_received = 0

    def on_frame(self, camera: str, stamp_ns: int, wall_s: float) -> None:
        self._frames[camera].append(wall_s)
        stamps = self._stamps[camera]
        stamps.append((stamp_ns, wall_s))
        while len(stamps) > 2 and stamps[0][0] < stamp_ns - 2 * self.window_s * 1e9:
            stamps.popleft()
        self._set_wall[stamp_ns] = max(self._set_wall.get(stamp_ns, 0.0), wall_s)
        if len(self._set_wall) > 100:
            del self._set_wall[min(self._set_wall)]

    def on_truth(self, stamp_ns: int, extensions_m) -> None:
        self._truth[stamp_ns] = np.asarray(extensions_m, dtype=float)
        if len(self._truth) > 100:
            del self._truth[min(self._truth)]

    def on_legs(self, stamp_ns: int, extensions_m, wall_s: float) -> None:
        self.legs_m = np.asarray(extensions_m, dtype=float)
        self.legs_stamp = stamp_ns
        self.legs_received += 1
        if stamp_ns in self._set_wall:
            self._latency.append(wall_s - self._set_wall[stamp_ns])
        if stamp_ns in self._truth:
            self._errors.append(self.legs_m - self._truth[stamp_ns])

    def fps(self, camera: str, now_wall: float) -> float:
        q = self._frames[camera]
        while q and q[0] < now_wall - self.window_s:
            q.popleft()
        return len(q) / self.window_s

    def on_clock(self, clock_s: float, wall_s: float) -> None:
        """A sample of the node's clock (sim time) at wall time ``wall_s``."""
        self._clock.append((wall_s, clock_s))
        while len(self._clock) > 2 and self._clock[1][0] <= wall_s - self.window_s - 1e-3:
            self._clock.popleft()

    def real_time_factor(self) -> float:
        """Clock seconds per wall second over the last window_s; nan before two samples."""
        if len(self._clock) < 2:
            return float('nan')
        (w0, c0), (w1, c1) = self._clock[0], self._clock[-1]
        return (c1 - c0) / (w1 - w0) if w1 > w0 else float('nan')

    def fps_sim(self, camera: str, now_wall: float) -> float:
        """Frames of ``camera`` per second of sim time: its stamps in the last window_s of sim
        time before the newest stamp every live camera has delivered (a camera with no frame
        for a second of wall time is not live; with none live, 0)."""
        live = [q[-1][0] for c, q in self._stamps.items() if q and q[-1][1] > now_wall - 1.0]
        q = self._stamps[camera]
        if not live or not q:
            return 0.0
        end = min(live)
        start = end - self.window_s * 1e9
        return sum(1 for s, _ in q if start < s <= end) / self.window_s

    def latency_ms(self) -> tuple[float, float]:
        """(median, p99) in ms over the recent frame sets; nan when none."""
        if not self._latency:
            return float('nan'), float('nan')
        a = np.array(self._latency) * 1e3
        return float(np.median(a)), float(np.percentile(a, 99))

    def error_rms_mm(self) -> float:
        if not self._errors:
            return float('nan')
        return float(np.sqrt(np.mean(np.square(self._errors))) * 1e3)

    def line(self, now_wall: float) -> str:
        rate = self.fps_sim if self.sim_time else self.fps
        fps = ' '.join(f'{c[-1] if c.startswith("camera_") else c}:{rate(c, now_wall):4.1f}'
                       for c in self.cameras)
        if self.sim_time:
            fps = f'(sim time) {fps} | real time x{self.real_time_factor():.2f}'
        med, p99 = self.latency_ms()
        legs = ('legs mm: --' if self.legs_m is None else
                'legs mm: ' + ' '.join(f'{v * 1e3:7.3f}' for v in self.legs_m))
        err = self.error_rms_mm()
        err_text = '' if np.isnan(err) else f' | err vs truth {err:.4f} mm rms'
        return (f'fps {fps} | latency image->legs {med:6.1f} ms (p99 {p99:6.1f}) | '
                f'{legs}{err_text}')
