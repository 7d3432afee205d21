"""The Fast DDS transport profile the package's executables load, the C allocator's settings
for frame-sized buffers, and a two-process probe of image delivery.

:func:`apply_transport_profile` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at the shipped
``config/fastdds_profile.xml`` (a 64 MiB shared-memory segment, so 640x480 and larger frames
survive the trip between processes) unless the user has set that variable (or
``FASTDDS_DEFAULT_PROFILES_FILE``) already. Fast DDS reads the variable when the process
creates its first participant, so it must run before ``rclpy.init``: ``entry.run_node`` and
``pipeline.main`` call it first thing.

:func:`reuse_frame_memory` fixes glibc's malloc thresholds so that the few buffers of a frame's
size that each message taken or published allocates (a 1280x960 rgb8 image is 3.7 MB, copied
three times on the way into Python) are reused from the heap instead of being mapped fresh
and page-faulted in every time; ``entry.prepare`` calls it too (docs/design/frame-memory.md).

``python -m stewart_vision.ros.transport pub|sub --width W --height H --frames N --rate HZ
[--no-profile]`` is one side of a delivery check: the publisher sends N rgb8 frames on
``transport_probe/image`` once the subscriber is matched, the subscriber prints ``received <n>``
when the publisher has finished. Both sides use ROS's sensor-data QoS (best effort, keep last
5), so the count measures the transport, not how fast the subscriber's Python takes samples.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time

PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE_ENVS = (PROFILE_ENV, 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_profile.xml'


def profile_path() -> str | None:
    """The shipped profile: the source tree's (or editable install's) ``config/``, else the
    installed ``share/stewart_vision/config/``; None if neither has it."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    candidates = [os.path.join(os.path.dirname(package), 'config', PROFILE_NAME)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('stewart_vision'),
                                       'config', PROFILE_NAME))
    except Exception:  # noqa: BLE001 - not in an ament workspace
        pass
    candidates.append(os.path.join(sys.prefix, 'share', 'stewart_vision', 'config',
                                   PROFILE_NAME))
    return next((c for c in candidates if os.path.isfile(c)), None)


def apply_transport_profile(environ=os.environ) -> str | None:
    """Set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to the shipped profile unless one is set; return
    the profile file in effect (the user's, the shipped one, or None). Call before the first
    rclpy/DDS participant of the process: Fast DDS reads the variable only then."""
    for name in PROFILE_ENVS:
        if environ.get(name):
            return environ[name]
    path = profile_path()
    if path:
        environ[PROFILE_ENV] = path
    return path


# mallopt(3) parameters (glibc's malloc.h) and the values reuse_frame_memory sets.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 << 20     # glibc's largest: buffers below it come from the heap
TRIM_THRESHOLD_BYTES = 128 << 20    # free heap top kept for reuse before it is given back
MALLOC_ENVS = ('MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_')


def reuse_frame_memory(environ=os.environ) -> bool:
    """Pin glibc's mmap threshold (32 MiB) and trim threshold (128 MiB) in this process, so
    that a freed frame-sized buffer is reused by the next message instead of each one being
    mapped (or grown on the heap's top) afresh and faulted in page by page; return whether
    they were set. Left alone (False) when the user set ``MALLOC_MMAP_THRESHOLD_``,
    ``MALLOC_TRIM_THRESHOLD_`` or a ``glibc.malloc`` tunable, and where the C library has no
    ``mallopt`` (not glibc). Call early, before the first frames; it may be called again."""
    if any(environ.get(name) for name in MALLOC_ENVS) or 'glibc.malloc.' in environ.get(
            'GLIBC_TUNABLES', ''):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


TOPIC = 'transport_probe/image'


def _publish(args) -> int:
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header
    from rclpy.qos import qos_profile_sensor_data
    from stewart_vision.ros.conversions import image_to_msg
    rclpy.init()
    node = Node('transport_probe_pub')
    pub = node.create_publisher(Image, TOPIC, qos_profile_sensor_data)
    end = time.monotonic() + args.wait_s
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)             # let the subscriber's side of the match settle
    frame = np.random.default_rng(0).integers(0, 255, (args.height, args.width, 3), np.uint8)
    period = 1.0 / args.rate
    t0 = time.monotonic()
    for i in range(args.frames):
        msg = image_to_msg(frame, Header(frame_id=str(i)))
        pub.publish(msg)
        time.sleep(max(0.0, t0 + (i + 1) * period - time.monotonic()))
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _subscribe(args) -> int:
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image
    rclpy.init()
    node = Node('transport_probe_sub')
    got, last = set(), [None]

    def on_image(msg):
        got.add(msg.header.frame_id)
        last[0] = time.monotonic()
    node.create_subscription(Image, TOPIC, on_image, qos_profile_sensor_data)
    print('ready', flush=True)
    end = time.monotonic() + args.wait_s
    # Until every frame came, or 3 s passed without one after the first, or wait_s.
    while time.monotonic() < end and len(got) < args.frames:
        rclpy.spin_once(node, timeout_sec=0.1)
        if last[0] is not None and time.monotonic() - last[0] > 3.0:
            break
    print(f'received {len(got)}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='transport', description=__doc__.split('\n')[0])
    parser.add_argument('role', choices=('pub', 'sub'))
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--frames', type=int, default=30)
    parser.add_argument('--rate', type=float, default=30.0)
    parser.add_argument('--wait-s', type=float, default=30.0)
    parser.add_argument('--no-profile', action='store_true',
                        help='stock Fast DDS settings (the shipped profile is not loaded)')
    args = parser.parse_args(argv)
    if args.no_profile:
        for name in PROFILE_ENVS:
            os.environ.pop(name, None)
    else:
        apply_transport_profile()
    reuse_frame_memory()
    return _publish(args) if args.role == 'pub' else _subscribe(args)


def delivery(width: int, height: int, frames: int = 30, rate_hz: float = 30.0,
             profile: bool = True, timeout_s: float = 60.0) -> int:
    """Frames of ``width`` x ``height`` rgb8 that arrive from a publisher process in a
    subscriber process (both children of this one, in its ROS_DOMAIN_ID)."""
    import subprocess
    cmd = [sys.executable, '-m', 'stewart_vision.ros.transport']
    extra = ['--width', str(width), '--height', str(height), '--frames', str(frames),
             '--rate', str(rate_hz)] + ([] if profile else ['--no-profile'])
    env = dict(os.environ)
    if not profile:
        for name in PROFILE_ENVS:
            env.pop(name, None)
    sub = subprocess.Popen(cmd + ['sub'] + extra, stdout=subprocess.PIPE, text=True, env=env)
    try:
        sub.stdout.readline()           # 'ready'
        pub = subprocess.run(cmd + ['pub'] + extra, env=env, timeout=timeout_s,
                             capture_output=True, text=True)
        if pub.returncode != 0:
            raise RuntimeError(f'publisher failed: {pub.stderr[-500:]}')
        out, _ = sub.communicate(timeout=timeout_s)
    finally:
        if sub.poll() is None:
            sub.kill()
    lines = [ln for ln in out.splitlines() if ln.startswith('received ')]
    return int(lines[-1].split()[1]) if lines else 0


if __name__ == '__main__':
    raise SystemExit(main())
