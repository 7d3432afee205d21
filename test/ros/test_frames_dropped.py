"""The detector node's ``frames_dropped`` on free-running streams: a steady 10 Hz stream with
timer jitter counts none, a real gap counts its missing frames, a pause between two runs
counts none (the node's image callback fed directly, so no transport loss interferes)."""

import numpy as np
from std_msgs.msg import Header

from stewart_vision.ros.conversions import ns_to_stamp
from stewart_vision.ros.marker_detector import MarkerDetectorNode
from stewart_vision.ros.topics import Frame

MS = 1_000_000


def dropped_after(ros_context, stamps_ns):
    node = MarkerDetectorNode(context=ros_context)
    try:
        frame = np.zeros((120, 160, 3), np.uint8)
        for stamp in stamps_ns:
            node._on_image('camera_a', Frame(Header(
                stamp=ns_to_stamp(int(stamp)), frame_id='camera_a_optical_frame'), frame))
        return node.state['camera_a'].drops.dropped
    finally:
        node.destroy_node()


def test_frames_dropped_counts_real_gaps_only(ros_context):
    rng = np.random.default_rng(5)
    period = 100 * MS
    # 111 frames of a 10 Hz file replay whose timer fires up to 20 ms late or early (gaps of
    # 60-140 ms; the old smallest-gap rule counted 49 drops on this very stream).
    steady = 1_000 * MS + np.arange(111) * period + rng.uniform(-20, 20, 111) * MS
    assert dropped_after(ros_context, steady) == 0
    # Frames 40..44 missing: five drops.
    gap = np.delete(1_000 * MS + np.arange(80) * period, range(40, 45))
    assert dropped_after(ros_context, gap) == 5
    # Two runs 17 s apart (the old rule counted about 170).
    pause = np.concatenate([1_000 * MS + np.arange(30) * period,
                            21_000 * MS + np.arange(30) * period])
    assert dropped_after(ros_context, pause) == 0
