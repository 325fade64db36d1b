"""What every rehab node shares: parameters, diagnostics, readiness, rejection
counters, the spin loop and the clean shutdown path (rclpy)."""
