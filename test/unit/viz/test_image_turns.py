"""The view's image turns: the cameras take turns at the image rate, evenly spaced."""

import numpy as np


def test_cameras_take_turns_each_at_most_the_image_rate_and_evenly_spaced():
    from stewart_vision.viz.image_turns import ImageTurns
    turns = ImageTurns(['a', 'b', 'c'], rate_hz=5.0)
    everything = {'a', 'b', 'c'}
    taken = []
    for k in range(3000):                                   # 3 s in 1 ms steps, all ready
        t = k * 1e-3
        cam = turns.take(t, everything)
        if cam is not None:
            taken.append((t, cam))
    cams = [c for _, c in taken]
    assert cams[:6] == ['a', 'b', 'c', 'a', 'b', 'c']
    assert 44 <= len(taken) <= 46                           # 3 s x 5 Hz x 3 cameras
    gaps = np.diff([t for t, _ in taken])
    assert gaps.min() >= 1 / 15 - 1e-3 - 1e-9               # spread on a 1 ms step, no burst
    # One camera watched alone: still at most 5 Hz, not the three cameras' 15.
    alone = ImageTurns(['a', 'b', 'c'], rate_hz=5.0)
    times = [k * 1e-3 for k in range(3000) if alone.take(k * 1e-3, {'a'}) == 'a']
    assert len(times) in (15, 16) and np.diff(times).min() >= 0.2 - 1e-3 - 1e-9
    assert alone.take(10.0, set()) is None                  # nothing ready, nothing taken


def test_late_wakes_keep_the_image_rate():
    """The worker wakes with each set (30 Hz, jittered): a turn taken late must not push the
    next one later, or a 66.7 ms spacing on a 33 ms grid becomes 100 ms (10 images/s of 15)."""
    from stewart_vision.viz.image_turns import ImageTurns
    turns = ImageTurns(['a', 'b', 'c'], rate_hz=5.0)
    rng = np.random.default_rng(1)
    wakes = np.arange(0, 10, 1 / 30) + rng.uniform(0, 0.004, 300)
    taken = [(t, turns.take(t, {'a', 'b', 'c'})) for t in wakes]
    taken = [(t, c) for t, c in taken if c is not None]
    assert 140 <= len(taken) <= 151                         # 10 s x 15 images/s
    for cam in 'abc':
        assert sum(c == cam for _, c in taken) <= 51        # each at most 5 Hz
    # A long stall is not made up for by a burst.
    stalled = ImageTurns(['a'], rate_hz=5.0)
    assert stalled.take(0.0, {'a'}) == 'a' and stalled.take(5.0, {'a'}) == 'a'
    assert stalled.take(5.01, {'a'}) is None and stalled.take(5.2, {'a'}) == 'a'
