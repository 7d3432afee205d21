"""The camera node's backends, one module each, picked by name from :data:`BACKENDS` (as
apriltag_ros picks its pose method from a table).

A backend is built with the node (``BACKENDS[name](node)``): it reads its own parameters
(``<backend>.<name>``, declared by the node from :data:`SPECS`), opens its source, sets up what
drives it (the sim's trigger or ticks, a timer, a replay thread) and publishes through the
node's ``publish``; it has ``camera`` (the CameraModel camera_info carries), ``source`` and
``close()``. The sources are the core's (``stewart_vision.camera.sources.Source``); what is
ROS here is the driving.
"""

from __future__ import annotations

from stewart_vision.ros.camera_backends import bag, file, mujoco, v4l2

BACKENDS = {
    'mujoco': mujoco.MujocoBackend,
    'v4l2': v4l2.V4l2Backend,
    'file': file.FileBackend,
    'bag': bag.BagBackend,
}

# Every backend's parameters, scoped by the backend's name (``mujoco.trigger``).
SPECS = mujoco.SPECS + v4l2.SPECS + file.SPECS + bag.SPECS

# The flat names these parameters had before they were scoped: given now, the node refuses
# to start and names the new one. (jpeg_quality is not among them: the viewer has a
# parameter of that name, which a pipeline-wide ``-p jpeg_quality:=`` sets.)
RENAMED = {
    'trigger': 'mujoco.trigger', 'phase_s': 'mujoco.phase_s', 'jitter_s': 'mujoco.jitter_s',
    'supersample': 'mujoco.supersample', 'encoding': 'mujoco.encoding',
    'distortion': 'mujoco.distortion', 'device': 'v4l2.device', 'file_path': 'file.path',
    'loop': 'file.loop', 'bag_path': 'bag.path', 'replay_rate': 'bag.replay_rate',
    'replay_start_s': 'bag.replay_start_s', 'replay_delay_s': 'bag.replay_delay_s',
}
