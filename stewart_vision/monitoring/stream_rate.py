"""The period of a stream of stamps and the frames missing from it (no rclpy).

:class:`StreamPeriod` is the median gap between a stream's recent stamps; :class:`DropCounter`
counts the frames missing against that period, and starts again after a pause. The estimator's
synchroniser, the detector's ``frames_dropped`` and a triggered camera's dropped triggers use
them.
"""

from __future__ import annotations

from collections import deque


class StreamPeriod:
    """The median gap (ns) between the last ``history`` stamps of one stream (computed once
    per new gap: every image asks for it, and np.median of 15 numbers costs about as much as
    the rest of the synchroniser)."""

    def __init__(self, history: int = 15):
        self._gaps: deque = deque(maxlen=history)
        self._median: int | None = None
        self.last_ns: int | None = None

    def add(self, stamp_ns: int) -> int | None:
        """Record a stamp; return its gap to the previous one (None for the first)."""
        gap = None if self.last_ns is None else stamp_ns - self.last_ns
        if gap is not None and gap > 0:
            self.add_gap(gap)
        self.last_ns = stamp_ns
        return gap

    def add_gap(self, gap_ns: int) -> None:
        if gap_ns > 0:
            self._gaps.append(int(gap_ns))
            self._median = None

    @property
    def period_ns(self) -> int | None:
        if self._median is None and self._gaps:
            g = sorted(self._gaps)
            n = len(g)
            self._median = g[n // 2] if n % 2 else (g[n // 2 - 1] + g[n // 2]) // 2
        return self._median

    def reset(self) -> None:
        self._gaps.clear()
        self._median = None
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
