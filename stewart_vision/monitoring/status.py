"""What a node says about itself, with diagnostic_updater's meanings (no rclpy here).

diagnostic_updater is not installable here, so this is its small equivalent:

* :class:`FrequencyStatus` - events of one published (or received) stream against its expected
  rate: ``ERROR`` "no events" when nothing came for ``timeout_s`` (so a stream that stops is an
  ERROR within a second), ``WARN`` "frequency too low/high" when the rate over the last
  ``window_s`` is outside ``expected_hz * (1 -/+ tolerance)``, else ``OK``.
* :class:`TimestampStatus` - the delay of the stamps a stream carries against the clock:
  ``ERROR`` for a zero stamp, a stamp further in the future than ``max_future_s`` or older than
  ``max_delay_s`` since the last report, ``OK`` otherwise.
* :class:`Status` and :func:`worst` - one status (level, message, key/values) and how several
  combine.

Times are seconds; the caller passes ``now`` (monotonic wall time for frequencies, the node's
clock for stamps), so the classes are deterministic under test.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


@dataclass(frozen=True)
class Status:
    level: int
    message: str
    values: dict = field(default_factory=dict)


def worst(statuses, default: Status | None = None) -> Status:
    """The status with the highest level (the first of equals); messages of the others at that
    level are joined."""
    statuses = [s for s in statuses if s is not None]
    if not statuses:
        return default or Status(OK, 'ok')
    level = max(s.level for s in statuses)
    top = [s for s in statuses if s.level == level]
    values = {}
    for s in statuses:
        values.update(s.values)
    return Status(level, '; '.join(dict.fromkeys(s.message for s in top)), values)


class FrequencyStatus:
    """Events of a stream against its expected rate (diagnostic_updater's FrequencyStatus).

    Args:
        expected_hz: the rate the stream should have; 0 or None: any rate is fine, only a
            stopped stream (no event for ``timeout_s``) is an error.
        tolerance: the fraction below (and above) ``expected_hz`` that is still OK.
        window_s: the rate is counted over the last ``window_s``.
        timeout_s: no event for this long is an ERROR; default: three expected periods, at
            least 0.2 s and at most 0.5 s (so with a 4 Hz report the ERROR comes within 0.75 s).
        check_high: also WARN when the rate is above ``expected_hz * (1 + tolerance)``.
    """

    def __init__(self, expected_hz: float | None, tolerance: float = 0.3, window_s: float = 1.0,
                 timeout_s: float | None = None, check_high: bool = False):
        if expected_hz is not None and not (math.isfinite(expected_hz) and expected_hz >= 0):
            raise ValueError(f'expected_hz must be >= 0, got {expected_hz!r}')
        if not 0 <= tolerance < 1:
            raise ValueError(f'tolerance must be in [0, 1), got {tolerance!r}')
        if not window_s > 0:
            raise ValueError(f'window_s must be > 0, got {window_s!r}')
        self.expected_hz = float(expected_hz or 0.0)
        self.tolerance = float(tolerance)
        self.window_s = float(window_s)
        if timeout_s is None:
            timeout_s = 0.5 if not self.expected_hz else min(0.5, max(0.2, 3 / self.expected_hz))
        self.timeout_s = float(timeout_s)
        self.check_high = check_high
        self.total = 0
        self._times: deque = deque()
        self._last: float | None = None

    def tick(self, now_s: float) -> None:
        """Record one event at ``now_s``."""
        self.total += 1
        self._last = now_s
        self._times.append(now_s)
        self._trim(now_s)

    def reset(self) -> None:
        self._times.clear()
        self._last = None

    def _trim(self, now_s: float) -> None:
        while self._times and self._times[0] < now_s - self.window_s:
            self._times.popleft()

    def rate_hz(self, now_s: float) -> float:
        self._trim(now_s)
        return len(self._times) / self.window_s

    def status(self, now_s: float) -> Status:
        rate = self.rate_hz(now_s)
        values = {'events_in_window': len(self._times), 'events_total': self.total,
                  'window_s': f'{self.window_s:g}', 'frequency_hz': f'{rate:.2f}',
                  'target_frequency_hz': f'{self.expected_hz:g}'}
        if self._last is None:
            return Status(ERROR, 'no events yet', values)
        silent = now_s - self._last
        values['since_last_event_s'] = f'{silent:.3f}'
        if silent > self.timeout_s:
            return Status(ERROR, f'no events for {silent:.2f} s', values)
        if self.expected_hz:
            if rate < self.expected_hz * (1 - self.tolerance):
                return Status(WARN, f'frequency too low: {rate:.1f} Hz, expected '
                                    f'{self.expected_hz:g} Hz', values)
            if self.check_high and rate > self.expected_hz * (1 + self.tolerance):
                return Status(WARN, f'frequency too high: {rate:.1f} Hz, expected '
                                    f'{self.expected_hz:g} Hz', values)
        return Status(OK, f'{rate:.1f} Hz', values)


class TimestampStatus:
    """Delay of a stream's stamps against the clock (diagnostic_updater's TimeStampStatus).

    Each report covers the stamps seen since the previous one (as diagnostic_updater's does);
    with none since, the status says so (WARN), and the last problem stays visible for
    ``hold_s`` so that a single bad stamp is not missed between two reports.
    """

    def __init__(self, max_future_s: float = 0.05, max_delay_s: float = 1.0,
                 hold_s: float = 1.0):
        self.max_future_s, self.max_delay_s, self.hold_s = max_future_s, max_delay_s, hold_s
        self.zero = self.future = self.late = 0
        self._min = self._max = None
        self._problem: tuple[float, str] | None = None

    def tick(self, stamp_s: float, now_s: float) -> str | None:
        """Record one stamp; return the problem with it (also remembered for the report)."""
        problem = None
        if stamp_s == 0:
            self.zero += 1
            problem = 'zero timestamp'
        else:
            delay = now_s - stamp_s
            self._min = delay if self._min is None else min(self._min, delay)
            self._max = delay if self._max is None else max(self._max, delay)
            if delay < -self.max_future_s:
                self.future += 1
                problem = f'timestamp {-delay:.3f} s in the future'
            elif delay > self.max_delay_s:
                self.late += 1
                problem = f'timestamp {delay:.3f} s old'
        if problem:
            self._problem = (now_s, problem)
        return problem

    def status(self, now_s: float) -> Status:
        values = {'zero_stamps': self.zero, 'future_stamps': self.future,
                  'late_stamps': self.late}
        if self._min is not None:
            values['earliest_delay_s'] = f'{self._min:.4f}'
            values['latest_delay_s'] = f'{self._max:.4f}'
        had = self._min is not None
        self._min = self._max = None
        if self._problem and now_s - self._problem[0] <= self.hold_s:
            return Status(ERROR, self._problem[1], values)
        if not had:
            return Status(WARN, 'no timestamps since the last report', values)
        return Status(OK, 'timestamps ok', values)
