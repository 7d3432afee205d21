"""Geometry: rigid poses and rotations, polygons, the platform description and its kinematics.

Owns frames (REP 103 base frame, plate frame), units (m, rad) and the leg numbering. Imports
nothing of the package but ``yaml_files``.
"""
