"""Command-line tools (calibration, marker sheet); each module has main(argv=None)."""
