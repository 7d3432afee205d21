"""Recording and replay of sessions as rosbag2 bags (MCAP storage, CDR, ros2msg schemas),
through the ``rosbags`` and ``mcap`` libraries (no rclpy): the bag writer behind ``record``,
the repair of a bag whose recorder was killed, and the replay source and timeline behind the
camera's ``backend: bag`` (a ``stewart_vision.camera.sources.Source``). Imports geometry and
camera (the replayed camera's model)."""
