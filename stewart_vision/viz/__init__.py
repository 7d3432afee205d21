"""Seeing the platform: the 3-D scene (entities built from a Platform, a plate Pose, the cameras
and the leg extensions, legs coloured by how much of their stroke they use), its encoding as a
Foxglove SceneUpdate and the view's Foxglove server, the view's worker thread, the
recorded-session loader and report plots, the platform figure, and the overlays.

ROS-free: the ROS shell (``stewart_vision/ros/scene_msgs.py``) turns the same entities into
``visualization_msgs/MarkerArray``, and ``stewart_vision/ros/viewer.py`` wires the view's
pieces into a node; ``tools/report.py`` is the report's command line. Imports geometry, camera
and detection's result types (and foxglove, matplotlib, rosbags).
"""
