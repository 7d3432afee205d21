"""The synchroniser of free-running cameras and the estimator's time policy (no ROS)."""

import numpy as np
import pytest

from stewart_vision.estimation.frame_sync import FrameSetSynchronizer
from stewart_vision.monitoring.stream_rate import DropCounter, StreamPeriod

CAMS = ('camera_a', 'camera_b', 'camera_c')
MS = 1_000_000
PERIOD = 33 * MS


def feed(sync, events):
    """events: (camera, stamp_ns, now_ns); returns the sets formed."""
    out = []
    for cam, stamp, now in events:
        s = sync.add(cam, stamp, (cam, stamp), now)
        if s is not None:
            out.append(s)
    return out


def free_running(phases_ms, frames, start=10_000 * MS, latency=5 * MS, jitter=0, seed=1):
    rng = np.random.default_rng(seed)
    ev = []
    for k in range(frames):
        for cam, ph in zip(CAMS, phases_ms):
            t = start + k * PERIOD + ph * MS + int(rng.uniform(-jitter, jitter))
            ev.append((cam, t, t + latency))
    return sorted(ev, key=lambda e: e[2])


def test_identical_stamps_are_the_zero_skew_case():
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    sets = feed(sync, free_running((0, 0, 0), 10))
    assert len(sets) == 10
    assert all(s.skew_ns == 0 and len(set(s.stamps.values())) == 1 for s in sets)


def test_free_running_cameras_give_a_set_per_frame_within_one_period():
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    sets = feed(sync, free_running((0, 11, 23), 60, jitter=2 * MS))
    # Until every camera has a measured period (two frames each) only identical stamps fuse.
    assert len(sets) >= 57
    assert sync.window_ns == pytest.approx(PERIOD, abs=2 * MS)
    used = set()
    for s in sets:
        assert s.stamp_ns == max(s.stamps.values())          # reference: the newest stamp
        assert s.skew_ns <= sync.window_ns
        assert 17 * MS <= s.skew_ns <= 27 * MS       # the tightest grouping: ~21-23 ms
        for cam, stamp in s.stamps.items():                 # each measurement fused once
            assert (cam, stamp) not in used
            used.add((cam, stamp))
            assert s.items[cam] == (cam, stamp)


def test_no_set_is_fused_from_stamps_further_apart_than_the_window():
    sync = FrameSetSynchronizer(CAMS, 500 * MS, window_ns=10 * MS)
    sets = feed(sync, free_running((0, 4, 23), 20))
    assert sets == []
    assert sync.stats.out_of_window > 0
    # The tightest grouping of phases 0, 4, 23 ms in 33 ms is (c, a, b): 14 ms.
    assert 'camera_c is 0.0140 s behind camera_b' in sync.last_problem
    assert 'window 0.0100 s' in sync.last_problem
    sync = FrameSetSynchronizer(CAMS, 500 * MS, window_ns=15 * MS)
    sets = feed(sync, free_running((0, 4, 23), 20))
    assert len(sets) >= 19 and all(s.skew_ns == 14 * MS for s in sets)


def test_a_stopped_camera_stops_the_sets_at_once_and_its_return_restarts_them():
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    ev = free_running((0, 11, 23), 30)
    last_c = max(t for c, t, _ in ev[:45] if c == 'camera_c')
    gap = [e for e in ev
           if not (e[0] == 'camera_c' and last_c < e[1] < last_c + 300 * MS)]
    sets = feed(sync, gap)
    # A set holding camera_c's last frame is stamped within one period of it; none later.
    during = [s for s in sets if last_c + PERIOD < s.stamp_ns < last_c + 300 * MS]
    assert during == []
    assert any(s.stamp_ns > last_c + 300 * MS for s in sets)
    # No set reuses camera_c's last measurement with newer ones of a and b.
    assert all(s.stamps['camera_c'] != last_c for s in sets if s.stamp_ns > last_c + 40 * MS)


def test_a_measurement_older_than_max_age_is_never_fused():
    sync = FrameSetSynchronizer(CAMS, 50 * MS)
    assert sync.add('camera_a', 1000 * MS, 1, 1100 * MS) is None
    assert sync.stats.stale == 1 and 'camera_a' in sync.last_problem
    # A newest measurement that aged while waiting for the others is not fused either.
    sync = FrameSetSynchronizer(CAMS, 50 * MS, window_ns=0)
    sync.add('camera_a', 1000 * MS, 1, 1001 * MS)
    sync.add('camera_b', 1000 * MS, 1, 1001 * MS)
    assert sync.add('camera_c', 1000 * MS, 1, 1060 * MS) is None
    assert 'old' in sync.last_problem


@pytest.mark.parametrize('stamp,counter,words', [
    (0, 'zero_stamps', 'zero stamp'),
    (18_000 * MS, 'future_stamps', 'ahead of the clock'),
])
def test_zero_and_future_stamps_are_refused_and_do_not_block_real_sets(stamp, counter, words):
    sync = FrameSetSynchronizer(CAMS, 500 * MS, future_tolerance_ns=100 * MS)
    now = 10_000 * MS
    assert sync.add('camera_a', stamp, 'bad', now) is None
    assert getattr(sync.stats, counter) == 1 and words in sync.last_problem
    # The real sets that follow are fused at once.
    sets = feed(sync, free_running((0, 0, 0), 5, start=now + MS))
    assert len(sets) == 5 and all(s.items['camera_a'] != 'bad' for s in sets)


def test_stamps_going_backwards_are_refused():
    sync = FrameSetSynchronizer(CAMS, 500 * MS, window_ns=0)
    now = 10_000 * MS
    for cam in CAMS:
        sync.add(cam, now, 'first', now + MS)
    assert sync.add('camera_b', now - 10 * MS, 'back', now + 2 * MS) is None
    assert sync.add('camera_b', now, 'repeat', now + 2 * MS) is None
    assert sync.stats.backwards_stamps == 2 and 'camera_b' in sync.last_problem
    assert sync.stats.emitted == 1


def test_a_clock_jump_back_resets_and_fusing_resumes_at_once():
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    before = feed(sync, free_running((0, 11, 23), 20, start=14_000 * MS))
    assert len(before) >= 17
    # Sim restart: the clock and the stamps start again at 1 s.
    after = feed(sync, free_running((0, 11, 23), 6, start=1_000 * MS))
    assert sync.stats.clock_resets == 1
    assert len(after) >= 5, sync.last_problem
    assert after[0].stamp_ns < 1_100 * MS


def test_drop_counter_counts_real_gaps_not_jitter_or_pauses():
    rng = np.random.default_rng(3)
    period = 100 * MS
    steady = DropCounter()
    t = 0
    for _ in range(111):
        t += period + int(rng.uniform(-30, 30) * MS)       # timer jitter of +-30 %
        steady.add(t)
    assert steady.dropped == 0
    gap = DropCounter()
    stamps = [k * period for k in range(20)] + [k * period for k in range(23, 40)]
    for s in stamps:
        gap.add(s)
    assert gap.dropped == 3                                  # frames 20, 21, 22
    pause = DropCounter()
    for s in [k * period for k in range(20)] + [17 * 1_000 * MS + k * period for k in range(20)]:
        pause.add(s)
    assert pause.dropped == 0 and pause.pauses == 1


def test_a_triggered_rig_skips_a_set_with_a_dropped_frame_instead_of_mixing_stamps():
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    ev = [e for e in free_running((0, 0, 0), 30)
          if not (e[0] == 'camera_c' and e[1] == 10_000 * MS + 12 * PERIOD)]
    sets = feed(sync, ev)
    assert sync.triggered and sync.window_ns == 0
    assert len(sets) == 29 and all(s.skew_ns == 0 for s in sets)
    assert sync.stats.superseded == 2             # camera_a's and camera_b's frames of it
    # The same rig turned free-running is noticed within a few periods.
    later = feed(sync, free_running((0, 11, 23), 30, start=12_000 * MS))
    assert len(later) >= 20 and all(0 < s.skew_ns <= sync.window_ns for s in later[-10:])


def test_a_triggered_rig_never_mixes_stamps_while_it_starts():
    """Triggered cameras that lose a frame while starting (camera_b's second): the periods
    are known after one interval, before the rig has shown it is triggered (three zero-skew
    sets), and a window of one period used to open and fuse frames 100 ms apart (a leg 1 mm
    off at 25 mm/s). Now stamps are only mixed once the cameras have shown they share none."""
    sync = FrameSetSynchronizer(CAMS, 500 * MS)
    events = [e for e in free_running((0, 0, 0), 12)
              if not (e[0] == 'camera_b' and e[1] == 10_000 * MS + PERIOD)]
    sets = feed(sync, events)
    assert len(sets) >= 8
    assert all(s.skew_ns == 0 for s in sets), [s.skew_ns for s in sets]


def test_stream_period_is_numpys_median_of_the_last_gaps():
    """The cached median equals int(np.median) of the last ``history`` positive gaps, after
    every stamp, odd and even counts, a reset and a stamp going back."""
    rng = np.random.default_rng(3)
    period = StreamPeriod(history=15)
    stamps = np.cumsum(rng.integers(-2_000_000, 40_000_000, size=200))
    gaps = []
    for i, stamp in enumerate(stamps):
        if i == 120:
            period.reset()
            gaps = []
        last = period.last_ns
        period.add(int(stamp))
        if last is not None and stamp - last > 0:
            gaps.append(int(stamp - last))
        want = int(np.median(gaps[-15:])) if gaps else None
        assert period.period_ns == want, i


@pytest.mark.parametrize('kwargs, message', [
    ({'max_age_ns': MS // 2}, 'max_age_s = 0.0005 is below its minimum 0.001'),
    ({'max_age_ns': 61_000 * MS}, 'max_age_s = 61.0 is above its maximum 60'),
    ({'max_age_ns': 500 * MS, 'window_ns': -1}, 'sync_window_s'),
    ({'max_age_ns': 500 * MS, 'future_tolerance_ns': 11_000 * MS}, 'future_tolerance_s'),
])
def test_the_synchroniser_takes_the_ranges_of_the_time_policy(kwargs, message):
    """One set of bounds: SyncConfig's (a max age of half a millisecond is refused by both,
    not accepted here and refused as a parameter)."""
    with pytest.raises(ValueError, match=message):
        FrameSetSynchronizer(CAMS, **kwargs)
