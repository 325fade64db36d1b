"""Recording the graph the way ``ros2 bag record`` does (``recorder_node``, rclpy) and
reading, analysing and repairing the bags (``bag``, no rclpy)."""
