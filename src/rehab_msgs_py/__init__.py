"""Shared contract of the rehab stack: errors, validation, configuration, topics.

Nothing in this package imports rclpy except :mod:`rehab_msgs_py.topics`, which
holds the message conversions and therefore needs the generated message types.
"""
