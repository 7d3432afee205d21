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


# --- frame-sized buffers in the C allocator -----------------------------------------------
_TAKE_FAULTS = r'''
import ctypes, resource, numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from stewart_vision.ros import transport

def faults_per_take(raw, n=20):
    deserialize_message(raw, Image)
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        msg = deserialize_message(raw, Image)     # the conversion rclpy's take does
        np.frombuffer(msg.data, np.uint8).sum()
        del msg
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / n

m = Image(height=960, width=1280, encoding='rgb8', step=3840)
m.data = np.random.default_rng(0).integers(0, 255, 960 * 1280 * 3, np.uint8).tobytes()
raw = serialize_message(m)
mallopt = ctypes.CDLL(None).mallopt
mallopt(transport.M_MMAP_THRESHOLD, 128 << 10)        # glibc's starting thresholds, before
mallopt(transport.M_TRIM_THRESHOLD, 128 << 10)        # any adaptation
before = faults_per_take(raw)
assert transport.reuse_frame_memory({})
print(before, faults_per_take(raw))
'''


def test_frame_buffers_are_reused_not_faulted_in_for_every_message():
    """The fault: with glibc's thresholds where they start (128 KiB), every buffer of a
    1280x960 rgb8 frame that taking an Image allocates is mapped afresh, and each message
    faults in over a frame's worth of pages (the processes graph then spent ~10 ms per image in
    the detector's take and fell behind). After reuse_frame_memory the buffers come back from
    the heap: almost no page faults per message."""
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items()
           if not k.startswith('MALLOC_') and k != 'GLIBC_TUNABLES'}
    out = subprocess.run([sys.executable, '-c', _TAKE_FAULTS], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    before, after = float(out[-2]), float(out[-1])
    frame_pages = 1280 * 960 * 3 / os.sysconf('SC_PAGE_SIZE')
    assert before > frame_pages, f'{before:.0f} faults per message: the fault did not show'
    assert after < 0.05 * frame_pages, f'{after:.0f} faults per message after the fix'


def test_reuse_frame_memory_leaves_the_users_malloc_settings_alone():
    from stewart_vision.ros.transport import reuse_frame_memory
    assert not reuse_frame_memory({'MALLOC_MMAP_THRESHOLD_': '65536'})
    assert not reuse_frame_memory({'MALLOC_TRIM_THRESHOLD_': '0'})
    assert not reuse_frame_memory({'GLIBC_TUNABLES': 'glibc.malloc.mmap_threshold=65536'})
