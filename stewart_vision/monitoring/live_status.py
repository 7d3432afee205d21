"""The once-a-second status line of the pipeline and the monitor (no rclpy).

Frame rate per camera, end-to-end latency (wall time from the moment the last camera of a frame
set published to the moment its leg lengths arrived), leg lengths in mm and, in simulation,
their error against ground truth.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class LiveStatus:
    def __init__(self, cameras: tuple[str, ...], window_s: float = 2.0):
        self.cameras = tuple(cameras)
        self.window_s = window_s
        self._frames = {c: deque() for c in self.cameras}     # wall times
        self._set_wall: dict[int, float] = {}                 # stamp -> wall of last camera
        self._latency = deque(maxlen=200)
        self._truth: dict[int, np.ndarray] = {}
        self._errors = deque(maxlen=200)
        self.legs_m: np.ndarray | None = None
        self.legs_stamp: int | None = None
        self.legs_received = 0

    def on_frame(self, camera: str, stamp_ns: int, wall_s: float) -> None:
        self._frames[camera].append(wall_s)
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
        fps = ' '.join(f'{c[-1] if c.startswith("camera_") else c}:{self.fps(c, now_wall):4.1f}'
                       for c in self.cameras)
        med, p99 = self.latency_ms()
        legs = ('legs mm: --' if self.legs_m is None else
                'legs mm: ' + ' '.join(f'{v * 1e3:7.3f}' for v in self.legs_m))
        err = self.error_rms_mm()
        err_text = '' if np.isnan(err) else f' | err vs truth {err:.4f} mm rms'
        return (f'fps {fps} | latency {med:6.1f} ms (p99 {p99:6.1f}) | {legs}{err_text}')
