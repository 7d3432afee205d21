"""Faults of the transport (issue 10): 640x480 frames between processes and the shipped
Fast DDS profile.

Each test first shows the fault happening, then the graph's answer (see
test/support/fault_probe.py).
"""

import os


# --- images between processes ---------------------------------------------------------------
def test_640x480_frames_arrive_between_processes_with_the_shipped_profile():
    """The fault: with the stock Fast DDS settings a 640x480 rgb8 frame (900 KiB) is larger
    than the 512 KiB shared-memory segment and most frames are lost between two processes;
    with the shipped profile (config/fastdds_profile.xml) >= 95 % arrive."""
    from stewart_vision.ros.transport import delivery
    stock = delivery(640, 480, frames=30, rate_hz=30.0, profile=False)
    shipped = delivery(640, 480, frames=30, rate_hz=30.0, profile=True)
    assert stock < 0.95 * 30, f'stock settings delivered {stock}/30: the fault did not show'
    assert shipped >= 0.95 * 30, f'{shipped}/30 with the shipped profile'


def test_the_profile_is_applied_only_when_the_user_has_none(tmp_path):
    from stewart_vision.ros.transport import PROFILE_ENV, apply_transport_profile, profile_path
    env = {}
    assert apply_transport_profile(env) == profile_path() == env[PROFILE_ENV]
    assert profile_path().endswith(os.path.join('config', 'fastdds_profile.xml'))
    mine = str(tmp_path / 'mine.xml')
    env = {PROFILE_ENV: mine}
    assert apply_transport_profile(env) == mine and env[PROFILE_ENV] == mine
    env = {'FASTDDS_DEFAULT_PROFILES_FILE': mine}
    assert apply_transport_profile(env) == mine and PROFILE_ENV not in env
