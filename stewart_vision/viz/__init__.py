"""Seeing the platform: the 3-D scene (entities built from a Platform, a plate Pose, the cameras
and the leg extensions, legs coloured by how much of their stroke they use), its encoding as a
Foxglove SceneUpdate, the recorded-session loader and report plots, the platform figure, and
the detector's debug overlay.

ROS-free: the ROS shell (``stewart_vision/ros/viewer.py``) turns the same entities into
``visualization_msgs/MarkerArray`` and serves the Foxglove WebSocket; ``tools/report.py`` is the
report's command line. Imports geometry, camera and detection's result types (and foxglove,
matplotlib, rosbags).
"""
