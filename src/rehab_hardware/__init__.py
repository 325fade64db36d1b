"""The hardware interface of the robot side: read() and write() (no rclpy)."""
