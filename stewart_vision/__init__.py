"""stewart_vision: camera-based feedback for a 6-DOF 3x3 Stewart platform.

A ROS-free functional core, one subpackage per stage of the graph (geometry, camera, detection,
estimation, sim, calibration, control, monitoring), and the thin ROS 2 shell in
``stewart_vision.ros`` (nodes, pipeline, parameter specs, message conversions). The command-line
tools live in ``stewart_vision.tools``. No core module imports rclpy, a message package or ament.
"""
