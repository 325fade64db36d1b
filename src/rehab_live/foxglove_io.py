"""The live view's pieces around the Foxglove server: the QoS of its ROS
subscriptions, message classes by type name, the /robot_description subscription
note, CDR channels, and the link transforms (/tf) of a /joint_states sample."""
from __future__ import annotations

import importlib

import foxglove
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from rehab_live.schemas import ros2msg_schema
from rehab_msgs_py import contract
from rehab_mujoco.robot_description import link_transforms

__all__ = ['DescriptionRequests', 'cdr_channel', 'frame_transforms', 'message_class']

ROBOT_DESCRIPTION = contract.ROBOT_DESCRIPTION

FAST_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
SLOW_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)


def message_class(msgtype: str) -> type:
    """'sensor_msgs/msg/JointState' -> sensor_msgs.msg.JointState."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def cdr_channel(topic: str, msgtype: str) -> foxglove.Channel:
    """A Foxglove channel of ROS 2 CDR messages, with their ``ros2msg`` schema."""
    return foxglove.Channel(topic, message_encoding='cdr',
                            schema=foxglove.Schema(name=msgtype, encoding='ros2msg',
                                                   data=ros2msg_schema(msgtype)))


def noop(_msg) -> None:
    pass


class DescriptionRequests(foxglove.ServerListener):
    """Notes a viewer's subscription to /robot_description (the server's thread)."""

    def __init__(self):
        self.pending = False

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == ROBOT_DESCRIPTION:
            self.pending = True


def frame_transforms(robot, joint_states_cdr: bytes, stamp_ns: int) -> FrameTransforms | None:
    """The link transforms at the joint positions of this /joint_states (CDR), or None
    when it does not carry our joints."""
    msg = deserialize_message(joint_states_cdr, JointState)
    names = list(msg.name)
    try:
        q = [msg.position[names.index(n)] for n in robot.joint_names]
    except (ValueError, IndexError):
        return None
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    stamp = Timestamp(sec=sec, nsec=nsec)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id=t.parent, child_frame_id=t.child,
                       translation=Vector3(x=t.translation_m[0], y=t.translation_m[1],
                                           z=t.translation_m[2]),
                       rotation=Quaternion(x=t.rotation_xyzw[0], y=t.rotation_xyzw[1],
                                           z=t.rotation_xyzw[2], w=t.rotation_xyzw[3]))
        for t in link_transforms(robot, q)])
