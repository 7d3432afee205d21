"""V4L2 frames are stamped with the driver's capture time mapped onto the node's clock
(a fake capture object stands in for the device)."""

import numpy as np

from stewart_vision.camera.sources import DriverClock, V4l2Source

MS = 1_000_000


class FakeClocks:
    """CLOCK_MONOTONIC and a node clock 1000 s ahead of it, advanced by hand."""

    def __init__(self):
        self.mono = 50_000 * MS

    def monotonic_ns(self):
        return self.mono

    def node_ns(self):
        return self.mono + 1_000_000 * MS


class FakeCapture:
    """cv2.VideoCapture's surface: read() happens ``delay`` after the driver's capture."""

    def __init__(self, clocks, delay_ns):
        self.clocks, self.delay_ns = clocks, delay_ns
        self.capture_ms = None

    def isOpened(self):
        return True

    def set(self, prop, value):
        return True

    def read(self):
        capture = self.clocks.mono
        self.clocks.mono += self.delay_ns            # transfer + queueing before read returns
        self.capture_ms = capture / 1e6
        return True, np.zeros((4, 6, 3), np.uint8)

    def get(self, prop):
        import cv2
        if prop != cv2.CAP_PROP_POS_MSEC:
            return -1.0                              # no such property (the read-backs)
        return self.capture_ms

    def release(self):
        pass


def test_frames_carry_the_capture_time_on_the_node_clock_not_the_read_time():
    clocks = FakeClocks()
    cap = FakeCapture(clocks, delay_ns=45 * MS)
    source = V4l2Source('/dev/fake', 6, 4, 30.0, clocks.node_ns, capture=cap)
    source.clock.monotonic_ns = clocks.monotonic_ns      # the fake CLOCK_MONOTONIC
    stamps, reads = [], []
    for _ in range(5):
        capture_node = clocks.node_ns()
        source.read()
        reads.append(clocks.node_ns())
        stamps.append(source.last_stamp_ns)
        assert source.last_stamp_ns == capture_node
        clocks.mono += 33 * MS - 45 * MS + 33 * MS
    assert all(r - s == 45 * MS for r, s in zip(reads, stamps))
    assert source.clock.fallbacks == 0


def test_missing_future_or_ancient_capture_times_fall_back_to_the_read_time():
    clocks = FakeClocks()
    clock = DriverClock(clocks.node_ns, clocks.monotonic_ns)
    now = clocks.node_ns()
    assert clock.stamp_ns(0.0) == now
    assert clock.stamp_ns(float('nan')) == now
    assert clock.stamp_ns((clocks.mono + 10 * MS) / 1e6) == now          # in the future
    assert clock.stamp_ns((clocks.mono - 5_000 * MS) / 1e6) == now       # 5 s old
    assert clock.fallbacks == 4
    assert clock.stamp_ns((clocks.mono - 20 * MS) / 1e6) == now - 20 * MS
