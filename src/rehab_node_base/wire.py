"""The hot topics on the wire: decoded from a raw CDR buffer (fast path,
rehab_msgs_py.fastpath) or a message, and encoded as the one or the other."""
from __future__ import annotations

from rehab_msgs_py import topics

__all__ = ['Wire']


class Wire:
    def __init__(self, joint_names, dt_ns: int, fast_path: bool):
        self.names, self.dt_ns, self.fast_path = joint_names, dt_ns, fast_path
        self.raw = topics.RawDecoder(joint_names)

    def decode_state(self, msg, topic: str, need_velocity: bool = False):
        """A JointSample from a raw buffer or a JointState message."""
        if isinstance(msg, bytes):
            return self.raw.joint_state(msg, topic, need_velocity=need_velocity)
        return topics.decode_joint_state(msg, topic, need_velocity=need_velocity,
                                         names=self.names)

    def decode_reference(self, msg):
        """The /reference horizon (topics.decode_reference_horizon)."""
        if isinstance(msg, bytes):
            return self.raw.reference_horizon(msg, self.dt_ns)
        return topics.decode_reference_horizon(msg, self.dt_ns, names=self.names)

    def decode_command(self, msg):
        if isinstance(msg, bytes):
            return self.raw.command(msg)
        return topics.decode_command(msg)

    def state_out(self, stamp_ns: int, position_rad, velocity_radps=None):
        """What to publish on a JointState topic: bytes on the fast path."""
        if self.fast_path:
            return self.raw.joints.encode(stamp_ns, position_rad, velocity_radps)
        return topics.joint_state_msg(stamp_ns, position_rad, velocity_radps, self.names)

    def command_out(self, torque_nm, stamp_ns: int):
        if self.fast_path:
            return self.raw.commands.encode(torque_nm, stamp_ns)
        return topics.command_msg(torque_nm, stamp_ns)

    def stats(self) -> dict:
        return {'decoded_fast': self.raw.fast, 'decoded_full': self.raw.slow}
