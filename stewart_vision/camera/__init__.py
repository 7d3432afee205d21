"""Cameras: the pinhole-and-plumb_bob camera model (projection, distortion, calibration files),
the designed camera rig, the Source interface of the camera node's frame sources and the real
ones (V4L2, files). Imports ``geometry``."""
