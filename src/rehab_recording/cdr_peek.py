"""Reading a tick stamp or a string straight from serialized CDR, without
deserializing the message (the recorder's hot loop)."""
from __future__ import annotations

import struct

from rehab_msgs_py import contract

__all__ = ['command_stamp_ns', 'header_stamp_ns', 'string_data']


def _endian(data: bytes) -> str:
    return '<' if len(data) > 1 and data[1] & 1 else '>'


def header_stamp_ns(data: bytes) -> int:
    """Stamp of a message that starts with builtin_interfaces/Time (Header or Clock)."""
    sec, nsec = struct.unpack_from(_endian(data) + 'iI', data, 4)
    return sec * 1_000_000_000 + nsec


def command_stamp_ns(data: bytes) -> int | None:
    """The ``stamp_ns=<int>`` label of a Float64MultiArray command (layout.dim[0].label)."""
    e = _endian(data)
    (count,) = struct.unpack_from(e + 'I', data, 4)
    if count == 0:
        return None
    (length,) = struct.unpack_from(e + 'I', data, 8)
    label = data[12:12 + max(length - 1, 0)].decode('utf-8', 'replace')
    if not label.startswith(contract.STAMP_LABEL):
        return None
    try:
        return int(label[len(contract.STAMP_LABEL):])
    except ValueError:
        return None


def string_data(data: bytes) -> str:
    """std_msgs/String payload."""
    (length,) = struct.unpack_from(_endian(data) + 'I', data, 4)
    return data[8:8 + max(length - 1, 0)].decode('utf-8', 'replace')

