"""The one definition of a control tick (sample, observe, control, apply) and the
offline engine that runs it.  It composes plant, observer and controller, so it sits
below all three.  No rclpy import."""
