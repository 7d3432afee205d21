"""Exact-stamp synchronisation of the three cameras' measurements (no rclpy).

A frame set is complete when every camera has delivered an item with the same stamp. Sets that
can no longer complete (a newer set completed first) are dropped, as are items older than
``max_age_ns`` against the caller's clock and items older than the last set emitted. Nothing
is ever emitted with a camera missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SyncStats:
    emitted: int = 0
    incomplete_dropped: int = 0   # sets overtaken by a newer complete set
    stale: int = 0                # items older than max_age at arrival
    late: int = 0                 # items for a stamp at or before the last emitted set
    last_seen_ns: dict = field(default_factory=dict)   # camera -> caller clock at last item


@dataclass(frozen=True)
class FrameSet:
    stamp_ns: int
    items: dict


class FrameSetSynchronizer:
    def __init__(self, cameras: tuple[str, ...], max_age_ns: int, max_pending: int = 16):
        if not cameras:
            raise ValueError('FrameSetSynchronizer needs at least one camera')
        if max_age_ns <= 0:
            raise ValueError('max_age must be > 0')
        self.cameras = tuple(cameras)
        self.max_age_ns = int(max_age_ns)
        self.max_pending = max_pending
        self._pending: dict[int, dict] = {}
        self._last_emitted = -1
        self.stats = SyncStats()

    def add(self, camera: str, stamp_ns: int, item, now_ns: int) -> FrameSet | None:
        """Add one camera's item; return the frame set it completes, if any."""
        if camera not in self.cameras:
            raise ValueError(f'unknown camera {camera!r}; expected one of {self.cameras}')
        self.stats.last_seen_ns[camera] = now_ns
        if now_ns - stamp_ns > self.max_age_ns:
            self.stats.stale += 1
            return None
        if stamp_ns <= self._last_emitted:
            self.stats.late += 1
            return None
        entry = self._pending.setdefault(stamp_ns, {})
        entry[camera] = item
        if len(entry) < len(self.cameras):
            while len(self._pending) > self.max_pending:
                del self._pending[min(self._pending)]
                self.stats.incomplete_dropped += 1
            return None
        for stamp in [s for s in self._pending if s <= stamp_ns]:
            if stamp != stamp_ns:
                self.stats.incomplete_dropped += 1
            del self._pending[stamp]
        self._last_emitted = stamp_ns
        self.stats.emitted += 1
        return FrameSet(stamp_ns, entry)

    def silent_cameras(self, now_ns: int) -> list[str]:
        """Cameras that delivered nothing within max_age of now."""
        return [c for c in self.cameras
                if now_ns - self.stats.last_seen_ns.get(c, -10**30) > self.max_age_ns]
