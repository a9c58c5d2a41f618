"""ROS 2 nodes (rclpy): thin wrappers that convert messages and call the engine."""
