"""What the live view serves, without rclpy: channel schemas and CDR stamps.

Foxglove's ``ros2msg`` schema encoding is the concatenated message definition that
rosbag2 also writes into MCAP files (the type's own fields, then ``MSG: <dep>`` blocks);
``rosbags`` generates it for the Jazzy types.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

from rosbags.typesys import Stores, get_typestore

from rehab_msgs_py import contract

__all__ = ['LiveTopic', 'LIVE_TOPICS', 'ros2msg_schema', 'cdr_stamp_ns']

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
# types whose CDR payload starts with a builtin_interfaces/Time (Header.stamp or Clock.clock)
_STAMP_FIRST = {'sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped',
                'trajectory_msgs/msg/JointTrajectory', 'diagnostic_msgs/msg/DiagnosticArray',
                'rosgraph_msgs/msg/Clock'}


class LiveTopic(NamedTuple):
    name: str
    msgtype: str          # 'sensor_msgs/msg/JointState'
    decimate: bool        # per-tick (1 kHz) topics are sent at the display rate
    latched: bool         # TRANSIENT_LOCAL on our side: a late viewer sees the last value


_LATCHED = {contract.ESTOP, contract.RUN_INFO, contract.SAFETY_STATE}
_LOW_RATE = {contract.DIAGNOSTICS} | _LATCHED
LIVE_TOPICS: tuple[LiveTopic, ...] = tuple(
    LiveTopic(name, msgtype, decimate=name not in _LOW_RATE, latched=name in _LATCHED)
    for name, msgtype in contract.MESSAGE_TYPES.items())


def ros2msg_schema(msgtype: str) -> bytes:
    """The ``ros2msg`` schema text of a ROS 2 type, e.g. ``'sensor_msgs/msg/JointState'``."""
    text, _ = _TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


def cdr_stamp_ns(msgtype: str, data: bytes) -> int | None:
    """The stamp [ns] at the start of a CDR message of this type, else None."""
    if msgtype not in _STAMP_FIRST or len(data) < 12:
        return None
    endian = '<' if data[1] == 1 else '>'
    sec, nanosec = struct.unpack_from(endian + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec

