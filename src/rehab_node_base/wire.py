"""The hot topics on the wire: decoded from and encoded as raw CDR buffers
(rehab_msgs_py.fastpath; docs/reference/topics.md says why there is no typed path).
Every per-tick topic is published as these bytes, so the recorder's tap
(rehab_node_base.tap) copies exactly what goes on the wire."""
from __future__ import annotations

from rehab_msgs_py import topics
from rehab_msgs_py.fastpath import NamedValuesCodec, WrenchCodec

__all__ = ['Wire']


class Wire:
    def __init__(self, joint_names, dt_ns: int):
        self.names, self.dt_ns = joint_names, dt_ns
        self.raw = topics.RawDecoder(joint_names)
        self._status = NamedValuesCodec(topics.STATUS_FIELDS)
        self._wrench = WrenchCodec(topics.WRENCH_FRAME)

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

    def command_out(self, torque_nm, stamp_ns: int | None) -> bytes:
        """A command answering the sample stamped ``stamp_ns`` (None: no layout)."""
        if stamp_ns is None:
            return self.raw.commands.encode_unlabelled(torque_nm)
        return self.raw.commands.encode(torque_nm, stamp_ns)

    def truth_out(self, stamp_ns: int, position_rad, velocity_radps, effort_nm) -> bytes:
        """/plant/ground_truth: the true state and the applied torque."""
        return self.raw.joints.encode(stamp_ns, position_rad, velocity_radps, effort_nm)

    def wrench_out(self, stamp_ns: int, force_n) -> bytes:
        return self._wrench.encode(stamp_ns, force_n)

    def status_out(self, values: dict, stamp_ns: int) -> bytes:
        """/controller/status (topics.status_msg's layout): STATUS_FIELDS' values."""
        return self._status.encode(stamp_ns, [float(values[n]) for n in topics.STATUS_FIELDS])

    def stats(self) -> dict:
        return {'decoded_fast': self.raw.fast, 'decoded_full': self.raw.slow}
