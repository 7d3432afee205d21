"""Cameras: the pinhole-and-plumb_bob camera model (projection, distortion, calibration files),
the designed camera rig, and the real image sources (V4L2, files). Imports ``geometry``."""
