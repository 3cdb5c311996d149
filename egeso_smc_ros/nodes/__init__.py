"""The ROS 2 shell: one small rclpy node per role; every equation comes from the core."""
