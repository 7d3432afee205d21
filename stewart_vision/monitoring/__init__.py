"""Monitoring: what the nodes report about themselves and the pipeline's live status line,
without ROS (the shell turns it into diagnostic_msgs). Imports nothing of the package."""
