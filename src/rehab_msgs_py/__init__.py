"""The contract between the nodes: topic names, QoS, message encode/decode helpers,
validation and errors.

:mod:`rehab_msgs_py.contract` (names, stamps, labels) imports no rclpy, so bag
analysis can use it offline; :mod:`rehab_msgs_py.topics` adds QoS profiles and the
message conversions, which need the generated message types.
"""
