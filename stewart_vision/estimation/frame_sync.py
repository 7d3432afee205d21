"""Frame sets from free-running cameras, and the estimator's time policy (no rclpy).

:class:`FrameSetSynchronizer` keeps each camera's recent measurements. A set holds one
measurement per camera such that

* none of them was used for a set already (a measurement is fused at most once, and never one
  older than the last one used from its camera),
* their stamps lie within the window (``max - min <= window_ns``), and
* none is older than ``max_age_ns`` against the caller's clock.

Which measurements go together follows from the stamps, not from the order they arrive in
(a busy detector delivers them late and out of order): the cameras' phases (latest stamps
modulo the frame period) say which camera closes each set (the one before the largest gap
between phases, so that the spread is the smallest possible) and how far behind it each
other camera is; a set is emitted as soon as the measurement of every camera near its
expected stamp (within half a period) has arrived. A set whose camera dropped that frame is
skipped with a diagnostic; a camera that stops stops the sets at once.

Identical stamps (triggered cameras) are the zero-skew case. The window is ``window_ns`` when
given, else derived: one frame period of the slowest camera, the median gap between its recent
stamps (three free-running cameras at one rate always have a newest frame each within one
period of each other, whatever their phases). Until every camera has a measured period, and
while the rig is triggered (its last sets all shared one stamp), only identical stamps are
fused, so a triggered rig that loses one camera's frame skips that set rather than fusing
stamps a period apart.

The time policy (one place, applied to every measurement before it is stored):

* a zero (or negative) stamp is refused;
* a stamp further than ``future_tolerance_ns`` ahead of the clock is refused (it is never
  fused, and since it is not stored it cannot block the real ones that follow);
* a stamp not newer than the previous one from that camera is refused (going backwards);
* a clock that jumps back (sim restart, bag loop) resets the synchroniser: every stored
  measurement and period is forgotten and the measurement is then taken as the first one, so
  fusing resumes at once (not after the length of the jump);
* a stamp older than ``max_age_ns`` is refused as stale (and a stored one that ages past it
  while its set is incomplete is dropped).

Each refusal and each set that cannot be formed leaves a one-line reason in
:attr:`FrameSetSynchronizer.last_problem` (which camera, how far apart; kept until the next
set) and a count in :attr:`SyncStats`; nothing is fused from it. :attr:`waiting` says what an
incomplete set waits for.

:class:`~stewart_vision.monitoring.stream_rate.StreamPeriod` gives each camera's period.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from stewart_vision.monitoring.stream_rate import StreamPeriod
from stewart_vision.ranges import check_ranges, ranged


@dataclass
class SyncStats:
    emitted: int = 0
    zero_stamps: int = 0
    future_stamps: int = 0
    backwards_stamps: int = 0
    stale: int = 0                # measurements older than max_age
    out_of_window: int = 0        # sets not formed: newest stamps further apart than the window
    superseded: int = 0           # measurements never fused: a newer set was formed first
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


# Stamps per camera, none shared with another camera, before the window opens.
_FREE_RUN_EVIDENCE = 3


@dataclass(frozen=True)
class SyncConfig:
    """The frame-set time policy in seconds, as the pose estimator's parameters give it."""
    max_age_s: float = ranged(0.5, ge=0.001, le=60.0, unit='s',
                              doc='Markers older than this (node clock) are not fused')
    sync_window_s: float = ranged(
        0.0, ge=0.0, le=10.0, unit='s', doc='Largest spread of the stamps of one frame set; 0: '
        'one frame period of the slowest camera (median gap of its marker stamps; identical '
        'stamps only until measured and while the cameras share stamps)')
    future_tolerance_s: float = ranged(
        0.2, ge=0.0, le=10.0, unit='s',
        doc='Markers stamped further ahead of the node clock are refused')

    def validate(self) -> None:
        """Raise ``ValueError`` (one line, what is allowed) for a field outside its range."""
        check_ranges(self)

    def synchronizer(self, cameras: tuple[str, ...]) -> FrameSetSynchronizer:
        """A FrameSetSynchronizer with this policy (a window of 0: the measured period)."""
        self.validate()
        window = self.sync_window_s
        return FrameSetSynchronizer(cameras, int(self.max_age_s * 1e9),
                                    int(window * 1e9) if window > 0 else None,
                                    int(self.future_tolerance_s * 1e9))


class FrameSetSynchronizer:
    """Builds frame sets from free-running (or triggered) cameras; see the module doc.

    Each camera keeps its last 8 unused measurements; ``add`` returns at most one set.

    Args:
        cameras: the cameras every set needs.
        max_age_ns: measurements older than this against the clock are never fused.
        window_ns: the largest skew of a set; None: one median frame period (see module doc).
        future_tolerance_ns: stamps further ahead of the clock than this are refused.

    Raises:
        ValueError: a time outside the range :class:`SyncConfig` declares for it.
    """

    def __init__(self, cameras: tuple[str, ...], max_age_ns: int, window_ns: int | None = None,
                 future_tolerance_ns: int = 200_000_000):
        if not cameras:
            raise ValueError('FrameSetSynchronizer needs at least one camera')
        SyncConfig(max_age_ns / 1e9, (window_ns or 0) / 1e9, future_tolerance_ns / 1e9).validate()
        self.cameras = tuple(cameras)
        self.max_age_ns = int(max_age_ns)
        self.fixed_window_ns = None if window_ns is None else int(window_ns)
        self.future_tolerance_ns = int(future_tolerance_ns)
        self.stats = SyncStats()
        self.last_problem = ''          # the last refusal, until a set is formed
        self.waiting = 'no measurement yet'
        self._last_now: int | None = None
        self._free_running = False      # kept by reset(): a clock jump does not change the rig
        self.reset()

    def reset(self) -> None:
        """Forget every stored measurement, stamp and period (the stats stay)."""
        self._buffers: dict[str, deque] = {c: deque(maxlen=8) for c in self.cameras}
        self._periods = {c: StreamPeriod() for c in self.cameras}
        self._closer: str | None = None
        self._recent_skews: deque = deque(maxlen=8)
        self._last_set_ns = 0
        self._recent_stamps = {c: deque(maxlen=_FREE_RUN_EVIDENCE) for c in self.cameras}

    @property
    def window_ns(self) -> int:
        """The current window: fixed, or derived: 0 (identical stamps only) until every camera
        has a measured period and while the rig is triggered (the last sets all had one
        stamp), else the slowest camera's median period."""
        if self.fixed_window_ns is not None:
            return self.fixed_window_ns
        period = self._period()
        if period is None or self.triggered or not self.free_running:
            return 0
        return min(period, self.max_age_ns)

    @property
    def free_running(self) -> bool:
        """The cameras do not share stamps: each has given its last few stamps and no stamp
        appears at two cameras. Until then (start-up, after a reset) only identical stamps are
        fused, so a triggered rig that loses a frame while starting never mixes stamps."""
        if not self._free_running:
            recent = [set(self._recent_stamps[c]) for c in self.cameras]
            if all(len(r) >= _FREE_RUN_EVIDENCE for r in recent) and not any(
                    a & b for i, a in enumerate(recent) for b in recent[i + 1:]):
                self._free_running = True
        return self._free_running

    @property
    def triggered(self) -> bool:
        """The cameras share stamps: the last (at least three) sets all had zero skew and the
        newest came within five periods of the newest measurement (a triggered rig that turns
        free-running is noticed)."""
        period = self._period()
        newest = max((self._periods[c].last_ns or 0) for c in self.cameras)
        return (len(self._recent_skews) >= 3 and not any(self._recent_skews)
                and period is not None and newest - self._last_set_ns <= 5 * period)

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
        self._recent_stamps[camera].append(stamp_ns)
        if now_ns - stamp_ns > self.max_age_ns:
            self._refuse('stale', f'{camera}: measurement {(now_ns - stamp_ns) / 1e9:.3f} s old '
                         f'(max_age {self.max_age_ns / 1e9:g} s) refused')
            return None
        self._buffers[camera].append((stamp_ns, item))
        return self._try_set(now_ns)

    def _period(self) -> int | None:
        periods = [self._periods[c].period_ns for c in self.cameras]
        return None if any(p is None for p in periods) else max(periods)

    def _layout(self, period: int) -> tuple[str, dict]:
        """The camera that closes each set (its stamp is the set's newest) and how far behind
        it each camera's stamp is in a set (ns, in [0, period)), from the phases of the
        cameras' latest stamps: the closer is the camera before the largest gap between
        phases, which makes the spread of a set the smallest possible."""
        last = {c: self._periods[c].last_ns for c in self.cameras}
        phase = {c: (last[c] - last[self.cameras[0]]) % period for c in self.cameras}
        order = sorted(self.cameras, key=lambda c: (phase[c], self.cameras.index(c)))
        gaps = [((phase[order[(i + 1) % len(order)]] - phase[c]) % period) or
                (period if i == len(order) - 1 else 0) for i, c in enumerate(order)]
        gap = dict(zip(order, gaps))
        # Hysteresis: with nearly equal gaps, jitter must not flip the grouping every frame.
        closer = max(order, key=gap.get)
        if self._closer in gap and gap[self._closer] >= gap[closer] - period // 8:
            closer = self._closer
        self._closer = closer
        return closer, {c: (phase[closer] - phase[c]) % period for c in self.cameras}

    def _try_set(self, now_ns: int) -> FrameSet | None:
        for c in self.cameras:
            buf = self._buffers[c]
            while buf and now_ns - buf[0][0] > self.max_age_ns:
                buf.popleft()
                self._refuse('stale', f'{c}: measurement aged past max_age '
                             f'({self.max_age_ns / 1e9:g} s) before its set was complete')
        waiting = [c for c in self.cameras if not self._buffers[c]]
        if waiting:
            self.waiting = f'waiting for a new measurement from {waiting}'
            return None
        # One stamp shared by every camera is the best set there is (zero skew).
        common = set.intersection(*({t for t, _ in self._buffers[c]} for c in self.cameras))
        if common:
            t = max(common)
            return self._emit({c: next(m for m in self._buffers[c] if m[0] == t)
                               for c in self.cameras})
        period = self._period()
        if period is None:          # periods unknown yet: identical stamps only
            self.waiting = 'no identical stamps yet (frame periods not measured)'
            return None
        if self.window_ns == 0:     # a triggered rig: a set with a camera's frame missing
            self._drop_unmatched(period)
            return None
        closer, behind = self._layout(period)
        while self._buffers[closer]:
            t = self._buffers[closer][0][0]
            members, missing = {closer: self._buffers[closer][0]}, None
            for c in self.cameras:
                if c == closer:
                    continue
                expected = t - behind[c]
                best = min(self._buffers[c], key=lambda m: abs(m[0] - expected))
                if abs(best[0] - expected) <= period // 2:
                    members[c] = best
                elif self._periods[c].last_ns < expected + period // 2:
                    self.waiting = f'waiting for {c} (expected near {expected / 1e9:.4f} s)'
                    return None
                else:
                    missing = c
                    break
            if missing is None:
                stamps = [m[0] for m in members.values()]
                skew = max(stamps) - min(stamps)
                if skew <= self.window_ns:
                    return self._emit(members)
                oldest = min(members, key=lambda c: members[c][0])
                newest = max(members, key=lambda c: members[c][0])
                self._refuse('out_of_window', f'{oldest} is {skew / 1e9:.4f} s behind '
                             f'{newest} (window {self.window_ns / 1e9:.4f} s)')
            else:
                self._refuse('out_of_window', f'{missing} has no measurement within half a '
                             f'period of {(t - behind[missing]) / 1e9:.4f} s (dropped frame)')
            self._buffers[closer].popleft()
        return None

    def _drop_unmatched(self, period: int) -> None:
        """Triggered rig: measurements whose stamp the other cameras have passed can never
        complete a set; drop them with a diagnostic."""
        passed = min(self._periods[c].last_ns for c in self.cameras)
        for c in self.cameras:
            buf = self._buffers[c]
            while buf and buf[0][0] < passed:
                t = buf.popleft()[0]
                self._refuse('out_of_window', f'{c}: no other camera has a frame stamped '
                             f'{t / 1e9:.4f} s (triggered cameras, window 0)')
        self.waiting = 'waiting for the other cameras\' frames of the same stamp'

    def _emit(self, members: dict) -> FrameSet:
        stamps = {c: members[c][0] for c in self.cameras}
        for c in self.cameras:                    # used, and everything older, is gone
            buf = self._buffers[c]
            while buf and buf[0][0] <= stamps[c]:
                self.stats.superseded += buf.popleft()[0] < stamps[c]
        skew = max(stamps.values()) - min(stamps.values())
        self.stats.emitted += 1
        self._recent_skews.append(skew)
        self._last_set_ns = max(stamps.values())
        self.stats.last_skew_ns = skew
        self.stats.max_skew_ns = max(self.stats.max_skew_ns, skew)
        self.last_problem = self.waiting = ''
        return FrameSet(max(stamps.values()), {c: members[c][1] for c in self.cameras}, stamps)

    def silent_cameras(self, now_ns: int) -> list[str]:
        """Cameras that delivered nothing within max_age of now (clock time)."""
        return [c for c in self.cameras
                if abs(now_ns - self.stats.last_seen_ns.get(c, -10**30)) > self.max_age_ns]
