"""Marker detection: the coarse-to-fine sub-pixel square detector, one module per stage
(configuration and result, coarse scan, outline trace, edge fit, square checks, tracker) and
its compiled kernels, synthetic test frames and the printable marker sheet. The entry is
``detector.detect_marker`` (and ``tracker.MarkerTracker`` per camera). Imports ``geometry``
only."""
