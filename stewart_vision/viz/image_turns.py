"""Which camera's image the view encodes next: the cameras take turns, each at most
``rate_hz`` on average, and the encodings are ``1 / (rate_hz * cameras)`` apart on average, so
that the work is spread evenly over time instead of coming in a burst of one image per
camera. Deadlines advance from the deadline, not from the (late) moment a turn was taken."""

from __future__ import annotations


class ImageTurns:
    def __init__(self, cameras, rate_hz: float):
        self.cameras = list(cameras)
        self.rate_hz = float(rate_hz)
        self._due = {c: float('-inf') for c in self.cameras}    # each camera's next turn
        self._next = float('-inf')                              # the next encoding of any
        self._last = None

    @property
    def spacing_s(self) -> float:
        return 1.0 / (self.rate_hz * max(1, len(self.cameras)))

    def take(self, now_s: float, ready) -> str | None:
        """The camera whose image to encode now, among those in ``ready`` (that have a new
        image), in turn after the last one taken; None while none is due."""
        if now_s < self._next:
            return None
        k = self.cameras.index(self._last) + 1 if self._last in self.cameras else 0
        for cam in self.cameras[k:] + self.cameras[:k]:
            if cam in ready and now_s >= self._due[cam]:
                self._last = cam
                self._due[cam] = _after(self._due[cam], now_s, 1.0 / self.rate_hz)
                self._next = _after(self._next, now_s, self.spacing_s)
                return cam
        return None


def _after(due_s: float, now_s: float, period_s: float) -> float:
    """The next deadline after one met at ``now_s``: a period after the deadline itself while
    the turn was less than a period late (a turn taken late does not push the next one later
    too), else a period after ``now_s`` (after a stall, no burst to make up for it)."""
    return due_s + period_s if now_s - due_s < period_s else now_s + period_s
