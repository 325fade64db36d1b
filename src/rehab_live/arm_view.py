"""The live view's arm in 3D: the URDF (rehab_mujoco.robot_description, from the
config) latched on /robot_description as robot_state_publisher does and sent to each
viewer that subscribes to it, and the link transforms of each forwarded /joint_states
on /tf (foxglove.FrameTransforms: tf2_msgs has no wheel here)."""
from __future__ import annotations

import foxglove.channels
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from rehab_live.foxglove_io import (
    LATCHED_QOS,
    DescriptionRequests,
    cdr_channel,
    frame_transforms,
)
from rehab_msgs_py import contract
from rehab_mujoco.robot_description import urdf_from_config

__all__ = ['ArmView']


class ArmView:
    """``sent`` counts the messages it gave the viewers."""

    def __init__(self, node, cfg, requests: DescriptionRequests):
        self.robot, self.requests = cfg.robot, requests
        self.urdf = urdf_from_config(cfg.robot, cfg.safety)
        self.publisher = node.create_publisher(String, contract.ROBOT_DESCRIPTION, LATCHED_QOS)
        self.publisher.publish(String(data=self.urdf))
        self.description_cdr = serialize_message(String(data=self.urdf))
        self.description_channel = cdr_channel(contract.ROBOT_DESCRIPTION, 'std_msgs/msg/String')
        self.tf_channel = foxglove.channels.FrameTransformsChannel(contract.TRANSFORMS_CHANNEL)
        self.sent = 0

    def send_description_if_asked(self, log_time_ns: int) -> None:
        """The URDF to the viewers, once a viewer has subscribed to it since last time."""
        if self.requests.pending:
            self.requests.pending = False
            self.description_channel.log(self.description_cdr, log_time=log_time_ns)
            self.sent += 1

    def wants_frames(self) -> bool:
        return self.tf_channel.has_sinks()

    def send_frames(self, joint_states_cdr: bytes, stamp_ns: int) -> None:
        """The link transforms at the joint positions of this /joint_states."""
        frames = frame_transforms(self.robot, joint_states_cdr, stamp_ns)
        if frames is not None:       # None: not our joints (the controller rejects it too)
            self.tf_channel.log(frames, log_time=stamp_ns)
            self.sent += 1
