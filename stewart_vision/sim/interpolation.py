"""The plate state at any instant from the sim's per-tick samples (no rclpy).

A free-running simulated camera captures at its own times, between the physics ticks. The
sim publishes the plate pose at every tick; :class:`PoseHistory` keeps the recent samples
and interpolates between the two around a time: position linear, orientation by slerp
(scipy). On the sim's demo trajectory with 10 ms ticks the interpolated pose is within
0.3 um of the physics at that instant once the start-up transient (the first 0.5 s) is over
(40 um during it; test/ros/test_free_running.py measures it). The camera renders the plate at
the interpolated pose, so that pose is exactly what its image shows, and the ground truth a
result is compared with is the same interpolation at the result's stamp.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from stewart_vision.geometry.pose import Pose


class PoseHistory:
    """Recent (stamp_ns, Pose) samples of one trajectory, in time order."""

    def __init__(self, maxlen: int = 256):
        self._samples: deque = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._samples)

    def reset(self) -> None:
        self._samples.clear()

    @property
    def latest_ns(self) -> int | None:
        return self._samples[-1][0] if self._samples else None

    @property
    def oldest_ns(self) -> int | None:
        return self._samples[0][0] if self._samples else None

    def add(self, stamp_ns: int, pose: Pose) -> bool:
        """Add a sample; a stamp not after the latest one (a restart) clears the history
        first and returns False."""
        restarted = bool(self._samples) and stamp_ns <= self._samples[-1][0]
        if restarted:
            self.reset()
        self._samples.append((int(stamp_ns), pose))
        return not restarted

    def at(self, stamp_ns: int) -> Pose | None:
        """The pose at ``stamp_ns`` (ns), interpolated between the samples around it; None
        outside the samples' span."""
        times = [t for t, _ in self._samples]
        if not times or stamp_ns < times[0] or stamp_ns > times[-1]:
            return None
        i = bisect.bisect_left(times, stamp_ns)
        if times[i] == stamp_ns:
            return self._samples[i][1]
        (t0, p0), (t1, p1) = self._samples[i - 1], self._samples[i]
        return interpolate(p0, p1, (stamp_ns - t0) / (t1 - t0))


def interpolate(p0: Pose, p1: Pose, u: float) -> Pose:
    """The pose a fraction ``u`` (0..1) of the way from ``p0`` to ``p1``: linear position,
    slerp orientation."""
    slerp = Slerp([0.0, 1.0], Rotation.from_quat([p0.quaternion, p1.quaternion]))
    q = slerp([u]).as_quat()[0]
    return Pose((1 - u) * p0.position + u * p1.position, q)


class FreeRunningClock:
    """The capture times of a free-running camera: ``phase_s + k / rate_hz`` plus a uniform
    random offset within ``+-jitter_s`` (seeded, so a run is reproducible), in ns.

    A camera that is late takes the newest capture time that is due and drops the ones it
    missed, as a real camera drops frames rather than queueing them: :attr:`dropped` counts
    the capture times passed over by :meth:`due` and those the caller gave up with
    :meth:`drop`.
    """

    def __init__(self, rate_hz: float, phase_s: float = 0.0, jitter_s: float = 0.0,
                 seed: str | int = 0):
        if not rate_hz > 0:
            raise ValueError('a free-running camera needs rate_hz > 0')
        self.period_ns = int(round(1e9 / rate_hz))
        if not 0 <= jitter_s * 1e9 < self.period_ns / 2:
            raise ValueError(f'jitter_s must be in [0, half a frame period '
                             f'{self.period_ns / 2e9:g} s)')
        self.phase_ns = int(round(phase_s * 1e9)) % self.period_ns
        self.jitter_ns = int(round(jitter_s * 1e9))
        if isinstance(seed, str):
            seed = int.from_bytes(seed.encode()[:8].ljust(8, b'\0'), 'little')
        self._rng = np.random.default_rng(seed)
        self.dropped = 0
        self.reset()

    def reset(self) -> None:
        self._next_k: int | None = None
        self._next_ns: int | None = None

    def _time(self, k: int) -> int:
        jitter = int(self._rng.integers(-self.jitter_ns, self.jitter_ns + 1)) \
            if self.jitter_ns else 0
        return self.phase_ns + k * self.period_ns + jitter

    def due(self, now_ns: int, earliest_ns: int | None = None) -> int | None:
        """The newest capture time at or before ``now_ns`` not returned yet (None if none);
        the first one is the first after ``earliest_ns`` (the oldest state known)."""
        if self._next_k is None:
            start = now_ns if earliest_ns is None else earliest_ns
            self._next_k = -(-(start - self.phase_ns + self.jitter_ns) // self.period_ns)
            self._next_ns = self._time(self._next_k)
        found = None
        while self._next_ns <= now_ns:
            if found is not None:
                self.dropped += 1
            found = self._next_ns
            self._next_k += 1
            self._next_ns = self._time(self._next_k)
        return found

    def drop(self) -> None:
        """Count a due capture time that the camera could not take (it was too late)."""
        self.dropped += 1
