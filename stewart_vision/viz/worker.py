"""The view's worker thread: one pass of work each time it is woken, and at least every
``poll_s`` without a wake.

A wake (:meth:`Worker.wake`, a ``threading.Event`` set: safe and cheap from any thread) starts
a pass after ``after_wake_s``, so that whoever woke it gets on first; the event is cleared
only by the wait it ended, so a wake that lands while a poll times out or a pass runs starts
the next pass instead of being lost, and one wake starts one pass. The design is in
docs/design/viewer-threading.md.
"""

from __future__ import annotations

import threading
import time
from typing import Callable


class Worker:
    """Runs ``work(now_monotonic_s)`` on a daemon thread of its own (see the module doc); an
    exception from ``work`` goes to ``on_error(exc)`` and the worker goes on."""

    def __init__(self, work: Callable[[float], None], on_error: Callable[[Exception], None],
                 name: str = 'viewer_worker', poll_s: float = 0.05, after_wake_s: float = 0.002):
        self.work = work
        self.on_error = on_error
        self.poll_s = float(poll_s)
        self.after_wake_s = float(after_wake_s)
        self.passes = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> 'Worker':
        self._thread.start()
        return self

    def wake(self) -> None:
        """Start a pass soon (from any thread)."""
        self._wake.set()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop after the pass under way, if any; waits for the thread up to ``timeout_s``."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._wake.wait(timeout=self.poll_s):
                self._wake.clear()
                self._stop.wait(self.after_wake_s)
            if self._stop.is_set():
                return
            try:
                self.work(time.monotonic())
            except Exception as exc:  # noqa: BLE001 - the view must never stop the node
                self.on_error(exc)
            self.passes += 1
