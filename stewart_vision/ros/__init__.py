"""The ROS 2 shell: one module per node (named as its executable), the all-in-one pipeline, the
parameter specs, QoS profiles, message conversions, diagnostics and the entry point. The only
part of the package (with ``tools``) that imports rclpy; it may import every core package."""
