"""Pose estimation: the data contract (measurements, estimates), the multiview and paper methods
and their table, and the synchronisation of the cameras' measurements into frame sets. Imports
``geometry`` and ``camera``."""
