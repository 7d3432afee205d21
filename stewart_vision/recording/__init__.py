"""Recording and replay of sessions as rosbag2 bags (MCAP storage, CDR, ros2msg schemas),
through the ``rosbags`` and ``mcap`` libraries (no rclpy): the bag writer behind ``record``,
the repair of a bag whose recorder was killed, and the replay source and timeline behind the
camera's ``backend: bag``. Imports nothing else of the package."""
