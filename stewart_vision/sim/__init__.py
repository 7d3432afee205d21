"""Simulation: the MuJoCo model generated from the platform description, its physics and
offscreen renders, rendering through a lens, and the simulated camera source. Imports
``geometry`` and ``camera`` (and MuJoCo: set ``MUJOCO_GL`` before importing)."""
