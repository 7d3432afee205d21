import os

import pytest

# MuJoCo renders offscreen; DDS discovery stays on this machine, in a domain of this test run's
# own (runs side by side must not hear each other). pytest.ini puts the source tree and
# test/support/ on sys.path.
os.environ.setdefault('MUJOCO_GL', 'egl')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))


@pytest.fixture
def ros_context():
    """A private rclpy context, shut down after the test."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope='module')
def platform():
    """The shipped platform description (stewart_vision/data/platform.yaml)."""
    from stewart_vision.geometry.platform import load_platform
    return load_platform()


@pytest.fixture(scope='module')
def cameras(platform):
    """The platform's three nominal cameras at 1280x960 (exact pinhole models)."""
    from stewart_vision.camera.rig import nominal_cameras
    return nominal_cameras(platform, 1280, 960)
