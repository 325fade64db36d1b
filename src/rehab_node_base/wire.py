"""The hot topics on the wire: decoded from and encoded as raw CDR buffers
(rehab_msgs_py.fastpath; docs/reference/topics.md says why there is no typed path)."""
from __future__ import annotations

from rehab_msgs_py import topics

__all__ = ['Wire']


class Wire:
    def __init__(self, joint_names, dt_ns: int):
        self.names, self.dt_ns = joint_names, dt_ns
        self.raw = topics.RawDecoder(joint_names)

    def decode_state(self, msg: bytes, topic: str, need_velocity: bool = False):
        """A JointSample from a raw buffer."""
        return self.raw.joint_state(msg, topic, need_velocity=need_velocity)

    def decode_reference(self, msg: bytes):
        """The /reference horizon (topics.decode_reference_horizon) from a raw buffer."""
        return self.raw.reference_horizon(msg, self.dt_ns)

    def decode_command(self, msg: bytes):
        return self.raw.command(msg)

    def state_out(self, stamp_ns: int, position_rad, velocity_radps=None) -> bytes:
        """What to publish on a JointState topic: prebuilt CDR."""
        return self.raw.joints.encode(stamp_ns, position_rad, velocity_radps)

    def command_out(self, torque_nm, stamp_ns: int) -> bytes:
        return self.raw.commands.encode(torque_nm, stamp_ns)

    def stats(self) -> dict:
        return {'decoded_fast': self.raw.fast, 'decoded_full': self.raw.slow}
