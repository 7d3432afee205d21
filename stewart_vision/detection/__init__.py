"""Marker detection: the coarse-to-fine sub-pixel square detector and its compiled kernels,
synthetic test frames and the printable marker sheet. Imports ``geometry`` only."""
