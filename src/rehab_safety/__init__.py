"""Safety logic shared by the controller and the plant/driver side (pure numpy, no rclpy)."""
