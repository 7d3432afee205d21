"""The view's worker thread (stewart_vision.viz.worker): one pass per wake, after the pause,
a pass at least every poll without one, a wake that lands as a poll times out starts the next
pass, an error in a pass does not stop it, and stop() ends it."""

import threading
import time

from stewart_vision.viz.worker import Worker


class Rig:
    """A worker whose event's wait is wrapped: ``woken`` holds the monotonic times of the
    waits a wake ended (not the polls), ``passes`` those of the passes; ``on_timeout`` runs
    on the worker thread right after a poll timed out."""

    def __init__(self, poll_s=0.05, after_wake_s=0.002, work=None):
        self.woken, self.passes, self.errors = [], [], []
        self.on_timeout = None
        self.worker = Worker(work or self.passes.append, self.errors.append, poll_s=poll_s,
                             after_wake_s=after_wake_s)
        event = self.worker._wake
        real_wait = event.wait

        def counting_wait(timeout=None):
            hit = real_wait(timeout)
            if hit:
                self.woken.append(time.monotonic())
            elif self.on_timeout is not None:
                self.on_timeout()
            return hit
        event.wait = counting_wait
        self.worker.start()

    def wait_for(self, cond, timeout_s=2.0) -> bool:
        end = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < end:
            time.sleep(0.002)
        return bool(cond())


def test_one_wake_starts_one_pass_after_the_pause():
    rig = Rig(poll_s=10.0, after_wake_s=0.03)   # no polls: every pass is a wake's
    try:
        for k in range(4):
            t0 = time.monotonic()
            rig.worker.wake()
            assert rig.wait_for(lambda: len(rig.passes) == k + 1), f'wake {k}: no pass'
            assert rig.passes[-1] - t0 >= 0.03                # the pause came first
            time.sleep(0.1)
            assert len(rig.passes) == k + 1 and len(rig.woken) == k + 1, 'a second pass'
    finally:
        rig.worker.stop()


def test_without_wakes_it_polls_every_poll_s():
    rig = Rig(poll_s=0.02)
    try:
        time.sleep(0.5)
        passes, woken = len(rig.passes), list(rig.woken)
    finally:
        rig.worker.stop()
    assert 10 <= passes <= 26 and woken == []


def test_a_wake_landing_as_a_poll_times_out_is_not_swallowed():
    """The wake is set on the worker thread right after a wait timed out (and before the
    event would have been cleared, were it cleared after every wait): the next wait ends
    at once, woken."""
    rig = Rig(poll_s=0.02)
    try:
        for k in range(3):
            landed = []
            rig.woken.clear()

            def wake_once():
                if not landed:
                    landed.append(time.monotonic())
                    rig.worker.wake()
            rig.on_timeout = wake_once
            assert rig.wait_for(lambda: rig.woken and landed, 1.0), f'{k}: wake swallowed'
            rig.on_timeout = None
            assert rig.woken[0] - landed[0] < 0.015            # not the next poll's timeout
    finally:
        rig.worker.stop()


def test_a_failing_pass_is_reported_and_the_worker_goes_on():
    calls = []

    def work(now):
        calls.append(now)
        if len(calls) == 1:
            raise RuntimeError('boom')
    rig = Rig(poll_s=0.01, work=work)
    try:
        assert rig.wait_for(lambda: len(calls) >= 3)
    finally:
        rig.worker.stop()
    assert [str(e) for e in rig.errors] == ['boom']


def test_stop_ends_the_thread_and_no_pass_runs_after_it():
    rig = Rig(poll_s=0.01)
    assert rig.wait_for(lambda: rig.passes)
    rig.worker.stop()
    assert not rig.worker.running
    n = len(rig.passes)
    rig.worker.wake()
    time.sleep(0.05)
    assert len(rig.passes) == n
    assert not any(t.name == 'viewer_worker' and t.is_alive() for t in threading.enumerate()
                   if t is rig.worker._thread)
