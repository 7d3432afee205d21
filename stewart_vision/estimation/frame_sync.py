"""Frame sets from free-running cameras, and the estimator's time policy (no rclpy).

:class:`FrameSetSynchronizer` keeps each camera's newest measurement. A set is formed from the
newest measurement of every camera as soon as

* none of them was used for a set already (a measurement is fused at most once, and never one
  older than the last one used from its camera),
* their stamps lie within the window (``max - min <= window_ns``), and
* none is older than ``max_age_ns`` against the caller's clock.

Identical stamps (triggered cameras) are the zero-skew case. The window is ``window_ns`` when
given, else derived: one frame period of the slowest camera, the median gap between its recent
stamps (three free-running cameras at one rate always have a newest frame each within one
period of each other, whatever their phases). Until every camera has a measured period only
identical stamps are fused.

The time policy (one place, applied to every measurement before it is stored):

* a zero (or negative) stamp is refused;
* a stamp further than ``future_tolerance_ns`` ahead of the clock is refused (it is never
  fused, and since it is not stored it cannot block the real ones that follow);
* a stamp not newer than the previous one from that camera is refused (going backwards);
* a clock that jumps back (sim restart, bag loop) resets the synchroniser: every stored
  measurement and period is forgotten and the measurement is then taken as the first one, so
  fusing resumes at once (not after the length of the jump);
* a stamp older than ``max_age_ns`` is refused as stale.

Each refusal and each set that cannot be formed leaves a one-line reason in
:attr:`FrameSetSynchronizer.last_problem` (which camera, how far apart) and a count in
:attr:`SyncStats`; nothing is fused from it.

:class:`StreamPeriod` (median period of a stream) and :class:`DropCounter` (frames missing
against that period, reset after a pause) serve the detector's ``frames_dropped`` too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


class StreamPeriod:
    """The median gap (ns) between the last ``history`` stamps of one stream."""

    def __init__(self, history: int = 15):
        self._gaps: deque = deque(maxlen=history)
        self.last_ns: int | None = None

    def add(self, stamp_ns: int) -> int | None:
        """Record a stamp; return its gap to the previous one (None for the first)."""
        gap = None if self.last_ns is None else stamp_ns - self.last_ns
        if gap is not None and gap > 0:
            self._gaps.append(gap)
        self.last_ns = stamp_ns
        return gap

    def add_gap(self, gap_ns: int) -> None:
        if gap_ns > 0:
            self._gaps.append(gap_ns)

    @property
    def period_ns(self) -> int | None:
        return int(np.median(self._gaps)) if self._gaps else None

    def reset(self) -> None:
        self._gaps.clear()
        self.last_ns = None


class DropCounter:
    """Frames missing from a stream, counted against its median period.

    A gap of ``n`` periods (rounded) counts ``n - 1`` dropped frames; jitter within half a
    period counts none. A gap longer than ``pause_periods`` periods (or a stamp going back) is
    a pause or a restart: nothing is counted and the period is measured afresh.
    """

    def __init__(self, pause_periods: float = 10.0, history: int = 15):
        self.pause_periods = float(pause_periods)
        self.period = StreamPeriod(history)
        self.dropped = 0
        self.pauses = 0

    def add(self, stamp_ns: int) -> int:
        """Record one frame's stamp (ns); return the frames counted as dropped before it."""
        last, period = self.period.last_ns, self.period.period_ns
        if last is None:
            self.period.last_ns = stamp_ns
            return 0
        gap = stamp_ns - last
        if gap <= 0 or (period is not None and gap > self.pause_periods * period):
            self.pauses += 1
            self.period.reset()
            self.period.last_ns = stamp_ns
            return 0
        self.period.last_ns = stamp_ns
        if period is None:
            self.period.add_gap(gap)
            return 0
        missed = max(0, int(round(gap / period)) - 1)
        # Only whole-period gaps teach the period, so a drop does not stretch it.
        if missed == 0:
            self.period.add_gap(gap)
        self.dropped += missed
        return missed


@dataclass
class SyncStats:
    emitted: int = 0
    zero_stamps: int = 0
    future_stamps: int = 0
    backwards_stamps: int = 0
    stale: int = 0                # measurements older than max_age
    out_of_window: int = 0        # sets not formed: newest stamps further apart than the window
    clock_resets: int = 0         # the clock jumped back: synchroniser reset
    last_skew_ns: int | None = None
    max_skew_ns: int = 0
    last_seen_ns: dict = field(default_factory=dict)   # camera -> caller clock at last item


@dataclass(frozen=True)
class FrameSet:
    """One fused set: ``items[camera]`` seen at ``stamps[camera]`` (ns); ``stamp_ns`` is the
    set's reference time, the newest of its stamps."""

    stamp_ns: int
    items: dict
    stamps: dict

    @property
    def skew_ns(self) -> int:
        return max(self.stamps.values()) - min(self.stamps.values())


class FrameSetSynchronizer:
    """Builds frame sets from free-running (or triggered) cameras; see the module doc.

    Args:
        cameras: the cameras every set needs.
        max_age_ns: measurements older than this against the clock are never fused.
        window_ns: the largest skew of a set; None: one median frame period (see module doc).
        future_tolerance_ns: stamps further ahead of the clock than this are refused.
    """

    def __init__(self, cameras: tuple[str, ...], max_age_ns: int, window_ns: int | None = None,
                 future_tolerance_ns: int = 200_000_000):
        if not cameras:
            raise ValueError('FrameSetSynchronizer needs at least one camera')
        if max_age_ns <= 0:
            raise ValueError('max_age must be > 0')
        if window_ns is not None and window_ns < 0:
            raise ValueError('the sync window must be >= 0')
        if future_tolerance_ns < 0:
            raise ValueError('the future tolerance must be >= 0')
        self.cameras = tuple(cameras)
        self.max_age_ns = int(max_age_ns)
        self.fixed_window_ns = None if window_ns is None else int(window_ns)
        self.future_tolerance_ns = int(future_tolerance_ns)
        self.stats = SyncStats()
        self.last_problem = 'no measurement yet'
        self._last_now: int | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every stored measurement, stamp and period (the stats stay)."""
        self._newest: dict[str, tuple[int, object]] = {}
        self._used_ns: dict[str, int] = {}
        self._periods = {c: StreamPeriod() for c in self.cameras}

    @property
    def window_ns(self) -> int:
        """The current window: fixed, or the slowest camera's median period (0 until every
        camera has one)."""
        if self.fixed_window_ns is not None:
            return self.fixed_window_ns
        periods = [self._periods[c].period_ns for c in self.cameras]
        if any(p is None for p in periods):
            return 0
        return min(max(periods), self.max_age_ns)

    def period_ns(self, camera: str) -> int | None:
        return self._periods[camera].period_ns

    def _refuse(self, counter: str, text: str) -> None:
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        self.last_problem = text

    def add(self, camera: str, stamp_ns: int, item, now_ns: int) -> FrameSet | None:
        """Add one camera's measurement taken at ``stamp_ns`` (ns, the clock's time base),
        arriving at clock time ``now_ns``; return the frame set it completes, if any."""
        if camera not in self.cameras:
            raise ValueError(f'unknown camera {camera!r}; expected one of {self.cameras}')
        stamp_ns, now_ns = int(stamp_ns), int(now_ns)
        if self._last_now is not None and now_ns < self._last_now:
            self.reset()
            self.stats.clock_resets += 1
            self.last_problem = (f'clock jumped back by {(self._last_now - now_ns) / 1e9:.3f} '
                                 's: synchroniser reset')
        self._last_now = now_ns
        self.stats.last_seen_ns[camera] = now_ns
        if stamp_ns <= 0:
            self._refuse('zero_stamps', f'{camera}: zero stamp refused')
            return None
        if stamp_ns - now_ns > self.future_tolerance_ns:
            self._refuse('future_stamps', f'{camera}: stamp {(stamp_ns - now_ns) / 1e9:.3f} s '
                         'ahead of the clock refused')
            return None
        previous = self._periods[camera].last_ns
        if previous is not None and stamp_ns <= previous:
            self._refuse('backwards_stamps', f'{camera}: stamp not newer than its last one '
                         f'(by {(previous - stamp_ns) / 1e9:.3f} s) refused')
            return None
        self._periods[camera].add(stamp_ns)
        if now_ns - stamp_ns > self.max_age_ns:
            self._refuse('stale', f'{camera}: measurement {(now_ns - stamp_ns) / 1e9:.3f} s old '
                         f'(max_age {self.max_age_ns / 1e9:g} s) refused')
            return None
        self._newest[camera] = (stamp_ns, item)
        return self._try_set(now_ns)

    def _try_set(self, now_ns: int) -> FrameSet | None:
        waiting = [c for c in self.cameras if c not in self._newest
                   or self._newest[c][0] <= self._used_ns.get(c, -1)]
        if waiting:
            self.last_problem = f'waiting for a new measurement from {waiting}'
            return None
        stamps = {c: self._newest[c][0] for c in self.cameras}
        oldest = min(stamps, key=stamps.get)
        newest = max(stamps, key=stamps.get)
        skew, window = stamps[newest] - stamps[oldest], self.window_ns
        if now_ns - stamps[oldest] > self.max_age_ns:
            # Cannot become fresh again: wait for that camera's next measurement.
            self._refuse('stale', f'{oldest}: newest measurement '
                         f'{(now_ns - stamps[oldest]) / 1e9:.3f} s old (max_age '
                         f'{self.max_age_ns / 1e9:g} s)')
            return None
        if skew > window:
            self._refuse('out_of_window', f'{oldest} is {skew / 1e9:.4f} s behind {newest} '
                         f'(window {window / 1e9:.4f} s)')
            return None
        items = {c: self._newest[c][1] for c in self.cameras}
        self._used_ns.update(stamps)
        self.stats.emitted += 1
        self.stats.last_skew_ns = skew
        self.stats.max_skew_ns = max(self.stats.max_skew_ns, skew)
        self.last_problem = ''
        return FrameSet(stamps[newest], items, stamps)

    def silent_cameras(self, now_ns: int) -> list[str]:
        """Cameras that delivered nothing within max_age of now (clock time)."""
        return [c for c in self.cameras
                if abs(now_ns - self.stats.last_seen_ns.get(c, -10**30)) > self.max_age_ns]
