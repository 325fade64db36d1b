"""The parameter schema of the stack and the loader of ``config/*.yaml``.

Read by every node and by every offline runner, so it sits above the components.
No rclpy import.
"""
