"""The ROS 2 shell: nodes that wire parameters and topics to the ROS-free core modules."""
