"""stewart_vision: camera-based feedback for a 6-DOF 3x3 Stewart platform.

The subpackages split into a ROS-free functional core (geometry, kinematics, detection,
estimation, calibration, the MuJoCo model) and a thin ROS 2 shell in ``stewart_vision.nodes``.
"""
