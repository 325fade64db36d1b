"""From a run's trajectory to numbers, figures and reports: summary, the node-log
trajectory, figures, HTML reports and the paper's claims.  No rclpy import."""
