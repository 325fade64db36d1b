"""A raw fast path for the hot topics: prebuilt CDR with the numbers patched in, and
decoding at fixed, checked offsets (no rclpy; rclpy.serialization is the oracle in the
tests).

Covers /joint_states and /observer/joint_states (``sensor_msgs/JointState``) and
/effort_controller/commands (``std_msgs/Float64MultiArray``), and the /reference
horizon (``trajectory_msgs/JointTrajectory``, :class:`TrajectoryCdr`).  A node publishes
the bytes (``publisher.publish(bytes)``) and subscribes with ``raw=True``.

The fast layout is exactly what our nodes send: little-endian CDR, empty frame_id,
``name`` equal to the configured joint names in that order, 2 positions, 0 or 2
velocities and efforts; a command with one layout dimension labelled
``stamp_ns=<digits>`` and 2 data values.  Every length, count, name and label byte is
checked; anything else -- other or more joint names, another order, a frame_id,
big-endian data, a truncated, over-long or garbage buffer -- is not decoded here: the
caller falls back to full deserialization (``rclpy.serialization.deserialize_message``)
and the normal validating decoder, so nothing is ever accepted unchecked.
Padding bytes are never read (Fast DDS leaves them uninitialised).
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ['JointStateCodec', 'NamedValuesCodec', 'WrenchCodec', 'CommandCodec',
           'TrajectoryCdr', 'PointRun']

_CDR_LE = b'\x00\x01'            # encapsulation: CDR, little endian
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_TWO = struct.Struct('<2d')


def _align(offset: int, size: int) -> int:
    """Align a buffer offset; CDR aligns relative to the end of the 4-byte encapsulation."""
    return offset + (-(offset - 4) % size)


class _JointLayout:
    """Byte offsets of one JointState shape (names fixed, a position per name;
    velocity/effort 0 or one per name)."""

    def __init__(self, names: Sequence[str], n_vel: int, n_eff: int):
        off = 12
        self.frame = off                     # uint32 1, then one NUL
        off = _align(off + 5, 4)
        self.name_count = off
        off += 4
        self.names = []                      # (offset, encoded length+chars+NUL)
        for name in names:
            off = _align(off, 4)
            raw = name.encode()
            self.names.append((off, _U32.pack(len(raw) + 1) + raw + b'\x00'))
            off += 4 + len(raw) + 1
        self.counts = []                     # (offset, value) of the three sequences
        self.values = []                     # offsets of position, velocity, effort
        size = off
        for n in (len(names), n_vel, n_eff):
            off = _align(off, 4)
            self.counts.append((off, n))
            off += 4
            if n:                            # the serializer aligns only written doubles
                off = _align(off, 8)
                self.values.append(off)
                off += 8 * n
            else:
                self.values.append(None)
            # rmw's size estimate aligns every double sequence, even an empty one
            size = _align(_align(size, 4) + 4, 8) + 8 * n
        # On the wire a message is as long as its data (what rosbags also insists on);
        # rclpy.serialization.serialize_message returns the (longer) size estimate.
        self.size = off
        self.sizes = {off, size}
        self.n_names = len(names)
        template = bytearray(self.size)
        template[0:4] = _CDR_LE + b'\x00\x00'
        template[self.frame:self.frame + 5] = _U32.pack(1) + b'\x00'
        template[self.name_count:self.name_count + 4] = _U32.pack(len(names))
        for offset, raw in self.names:
            template[offset:offset + len(raw)] = raw
        for offset, n in self.counts:
            template[offset:offset + 4] = _U32.pack(n)
        self.template = bytes(template)

    def matches(self, buf: bytes) -> bool:
        if len(buf) not in self.sizes or buf[0:2] != _CDR_LE:
            return False
        if buf[self.frame:self.frame + 5] != self.template[self.frame:self.frame + 5]:
            return False
        if _U32.unpack_from(buf, self.name_count)[0] != self.n_names:
            return False
        for offset, raw in self.names:
            if buf[offset:offset + len(raw)] != raw:
                return False
        return all(_U32.unpack_from(buf, o)[0] == n for o, n in self.counts)


class JointStateCodec:
    """Encode/decode the fast JointState layouts for these joint names (a parameter).

    ``decode`` returns ``(stamp_ns, position, velocity or None)`` as tuples of floats,
    or None when the buffer is not in a fast layout (then deserialize fully).
    Velocity None means the message had none; NaN values are returned as they are.
    """

    def __init__(self, joint_names: Sequence[str]):
        if len(joint_names) != 2:
            raise ValueError(f'joint_names: expected 2 names, got {list(joint_names)}')
        self.joint_names = tuple(joint_names)
        self.layouts = {(v, e): _JointLayout(self.joint_names, v, e)
                        for v in (0, 2) for e in (0, 2)}
        self._by_size: dict[int, list[_JointLayout]] = {}
        for layout in self.layouts.values():
            for size in layout.sizes:
                self._by_size.setdefault(size, []).append(layout)

    def encode(self, stamp_ns: int, position, velocity=None, effort=None) -> bytes:
        layout = self.layouts[(0 if velocity is None else 2, 0 if effort is None else 2)]
        buf = bytearray(layout.template)
        _STAMP.pack_into(buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _TWO.pack_into(buf, layout.values[0], float(position[0]), float(position[1]))
        if velocity is not None:
            _TWO.pack_into(buf, layout.values[1], float(velocity[0]), float(velocity[1]))
        if effort is not None:
            _TWO.pack_into(buf, layout.values[2], float(effort[0]), float(effort[1]))
        return bytes(buf)

    def decode(self, buf: bytes):
        for layout in self._by_size.get(len(buf), ()):
            if layout.matches(buf):
                sec, nsec = _STAMP.unpack_from(buf, 4)
                if sec < 0 or nsec >= 1_000_000_000:
                    return None
                position = _TWO.unpack_from(buf, layout.values[0])
                vel_off = layout.values[1]
                velocity = None if vel_off is None else _TWO.unpack_from(buf, vel_off)
                return sec * 1_000_000_000 + nsec, position, velocity
        return None


class NamedValuesCodec:
    """A JointState of one ``position`` per name and no velocity or effort (the
    controller's /controller/status): encode only, exactly as long as its data."""

    def __init__(self, names: Sequence[str]):
        self.layout = _JointLayout(names, 0, 0)
        self._values = struct.Struct(f'<{len(names)}d')

    def encode(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        buf = bytearray(self.layout.template)
        _STAMP.pack_into(buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        self._values.pack_into(buf, self.layout.values[0], *values)
        return bytes(buf)


class WrenchCodec:
    """``geometry_msgs/WrenchStamped`` with this frame_id and a force in x and y (the
    handle's /interaction_wrench): encode only."""

    def __init__(self, frame_id: str):
        raw = frame_id.encode() + b'\x00'
        off = 12 + 4 + len(raw)
        self._force = _align(off, 8)
        template = bytearray(self._force + 6 * 8)
        template[0:4] = _CDR_LE + b'\x00\x00'
        template[12:16] = _U32.pack(len(raw))
        template[16:16 + len(raw)] = raw
        self.template = bytes(template)

    def encode(self, stamp_ns: int, force) -> bytes:
        buf = bytearray(self.template)
        _STAMP.pack_into(buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _TWO.pack_into(buf, self._force, float(force[0]), float(force[1]))
        return bytes(buf)


class CommandCodec:
    """The fast Float64MultiArray command: one dim labelled ``stamp_ns=<digits>``,
    size 2, stride 2, data_offset 0, 2 values; or no dim and 2 values.  ``decode``
    returns ``(torque (2,) tuple, stamp_ns or None)`` or None (deserialize fully)."""

    PREFIX = b'stamp_ns='

    def __init__(self):
        self._templates: dict[int, tuple[bytes, int]] = {}

    def _template(self, digits: int) -> tuple[bytes, int]:
        cached = self._templates.get(digits)
        if cached is None:
            label_len = len(self.PREFIX) + digits + 1
            off = _align(12 + label_len, 4)
            buf = bytearray(_align(off + 16, 8) + 16)
            buf[0:4] = _CDR_LE + b'\x00\x00'
            buf[4:12] = _U32.pack(1) + _U32.pack(label_len)
            buf[12:12 + len(self.PREFIX)] = self.PREFIX
            struct.pack_into('<4I', buf, off, 2, 2, 0, 2)   # size, stride, data_offset, n
            cached = self._templates[digits] = (bytes(buf), _align(off + 16, 8))
        return cached

    def encode(self, torque_nm, stamp_ns: int) -> bytes:
        text = str(int(stamp_ns)).encode()
        template, data_off = self._template(len(text))
        buf = bytearray(template)
        buf[12 + len(self.PREFIX):12 + len(self.PREFIX) + len(text)] = text
        _TWO.pack_into(buf, data_off, float(torque_nm[0]), float(torque_nm[1]))
        return bytes(buf)

    # A command with no layout (what a plain ros2_control client sends): no dims,
    # data_offset, 2 values; 36 bytes.  Decoded too, with stamp None, so that a flood
    # of such commands holding NaN is refused without rclpy's deserialization.
    UNLABELLED_SIZE = 36
    _UNLABELLED_COUNTS = struct.Struct('<I4xI')      # dim count, (data_offset), n

    def encode_unlabelled(self, torque_nm) -> bytes:
        """A command with no layout (the controller's category-0 zero)."""
        buf = bytearray(self.UNLABELLED_SIZE)
        buf[0:4] = _CDR_LE + b'\x00\x00'
        self._UNLABELLED_COUNTS.pack_into(buf, 4, 0, 2)
        _TWO.pack_into(buf, 20, float(torque_nm[0]), float(torque_nm[1]))
        return bytes(buf)

    def decode(self, buf: bytes):
        if len(buf) == self.UNLABELLED_SIZE and buf[0:2] == _CDR_LE:
            if self._UNLABELLED_COUNTS.unpack_from(buf, 4) != (0, 2):
                return None
            return _TWO.unpack_from(buf, 20), None
        if len(buf) < 12 or buf[0:2] != _CDR_LE or _U32.unpack_from(buf, 4)[0] != 1:
            return None
        digits = _U32.unpack_from(buf, 8)[0] - len(self.PREFIX) - 1
        if not 1 <= digits <= 20:
            return None
        template, data_off = self._template(digits)
        if len(buf) != len(template):
            return None
        end = 12 + len(self.PREFIX) + digits
        text = buf[12 + len(self.PREFIX):end]
        if buf[12:12 + len(self.PREFIX)] != self.PREFIX or not text.isdigit() \
                or buf[end] != 0:
            return None
        off = _align(end + 1, 4)
        if struct.unpack_from('<4I', buf, off) != (2, 2, 0, 2):
            return None
        return _TWO.unpack_from(buf, data_off), int(text)


# ------------------------------------------------------------ trajectory_msgs/JointTrajectory
class PointRun(NamedTuple):
    """Consecutive trajectory points with the same sequence lengths, as arrays:
    ``sec`` (n,) int64 and ``nanosec`` (n,) int64 of ``time_from_start``, and
    ``sequences`` = (positions, velocities, accelerations, efforts), each (n, count)
    float64."""

    sec: np.ndarray
    nanosec: np.ndarray
    sequences: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    def points(self) -> list[tuple]:
        """Each point as (sec, nanosec, positions, velocities, accelerations, efforts),
        tuples of floats."""
        seqs = [[tuple(row) for row in seq.tolist()] for seq in self.sequences]
        return [(s, ns, *values) for s, ns, *values in
                zip(self.sec.tolist(), self.nanosec.tolist(), *seqs, strict=True)]


class TrajectoryCdr:
    """``trajectory_msgs/JointTrajectory`` (/reference) as raw little-endian CDR.

    The reference horizon is 100 points re-sent every 50 ticks, and the controller
    decodes it in the same thread that answers the samples: whatever it costs delays
    the sample behind it (1 in 50 ticks), so it is the tail of the sample-to-command
    latency; building 100 JointTrajectoryPoint objects, or even unpacking one struct
    per point, is the larger part of it (docs/benchmarks/graph.md, the horizon table).
    :meth:`parse_runs` walks the buffer once and
    reads each run of points alike (the same sequence lengths; a horizon after its
    first point) as one numpy array: ``(stamp_ns, frame_id, joint_names, runs)`` with
    :class:`PointRun` runs; :meth:`parse` gives the same points one tuple each.  Both
    are None when the buffer is not well-formed little-endian CDR of this type
    (truncated, a count larger than the buffer, a string without its NUL or not
    UTF-8): the caller then deserializes fully.  It checks structure only; the values
    are validated by the caller, as for a typed message.  ``encode`` writes bytes that
    deserialize to exactly the intended message (tested), padding zeroed, no trailing
    bytes.
    """

    _I32_U32 = struct.Struct('<iI')

    @classmethod
    def parse(cls, buf: bytes):
        parsed = cls.parse_runs(buf)
        if parsed is None:
            return None
        stamp_ns, frame_id, names, runs = parsed
        return stamp_ns, frame_id, names, [p for run in runs for p in run.points()]

    @classmethod
    def parse_runs(cls, buf: bytes):
        try:
            return cls._parse(buf)
        except (struct.error, UnicodeDecodeError, _Malformed):
            return None

    @classmethod
    def _parse(cls, buf: bytes):
        if len(buf) < 12 or buf[0:2] != _CDR_LE:
            return None
        end = len(buf)
        off = 4

        def u32() -> int:
            nonlocal off
            off = _align(off, 4)
            value = _U32.unpack_from(buf, off)[0]
            off += 4
            return value

        def string() -> str:
            nonlocal off
            n = u32()
            if n < 1 or off + n > end or buf[off + n - 1] != 0:
                raise _Malformed
            text = buf[off:off + n - 1].decode()
            off += n
            return text

        def doubles() -> np.ndarray:
            nonlocal off
            n = u32()
            if not n:
                return np.empty((1, 0))
            off = _align(off, 8)
            if off + 8 * n > end:
                raise _Malformed
            values = np.frombuffer(buf, '<f8', n, off).astype(float).reshape(1, n)
            off += 8 * n
            return values

        sec, nsec = cls._I32_U32.unpack_from(buf, off)
        off += 8
        frame_id = string()
        n_names = u32()
        if 5 * n_names > end - off:          # each string takes at least 5 bytes
            raise _Malformed
        names = [string() for _ in range(n_names)]
        n_points = u32()
        if 24 * n_points > end - off:        # each point takes at least 24 bytes
            raise _Malformed
        runs = []
        left = n_points
        counts = None     # the sequence lengths of the previous point: the next may be alike
        while left:
            off = _align(off, 4)
            if counts is not None:
                run = _point_fields(((off - 4) % 8, counts)).read_run(buf, off, left)
                if run is not None:
                    runs.append(run[0])
                    off, left = run[1], left - len(run[0].sec)
                    continue
            sequences = doubles(), doubles(), doubles(), doubles()
            off = _align(off, 4)
            p_sec, p_nsec = cls._I32_U32.unpack_from(buf, off)
            off += 8
            runs.append(PointRun(np.array([p_sec], dtype=np.int64),
                                 np.array([p_nsec], dtype=np.int64), sequences))
            left -= 1
            counts = tuple(seq.shape[1] for seq in sequences)
        if off > end:
            return None
        # Bytes after the data are ignored, as the full deserializer ignores them
        # (rclpy's serialize_message returns the rmw's longer size estimate).
        return sec * 1_000_000_000 + nsec, frame_id, names, runs

    @classmethod
    def encode(cls, stamp: tuple[int, int], joint_names: Sequence[str], sec, nanosec,
               positions, velocities, accelerations) -> bytes:
        """N points without efforts, empty frame_id: ``sec`` and ``nanosec`` (N,) of
        each point's time_from_start, the values (N, count) arrays; the stamp as
        (sec, nanosec).  Each run of points at one alignment is written as one numpy
        table (padding zeroed), the layout :meth:`parse_runs` reads."""
        out = bytearray(_CDR_LE + b'\x00\x00')

        def pad(size: int) -> None:
            out.extend(b'\x00' * (-(len(out) - 4) % size))

        def u32(value: int) -> None:
            pad(4)
            out.extend(_U32.pack(value))

        def string(text: str) -> None:
            raw = text.encode()
            u32(len(raw) + 1)
            out.extend(raw + b'\x00')

        out.extend(cls._I32_U32.pack(*stamp))
        string('')
        u32(len(joint_names))
        for name in joint_names:
            string(name)
        n = len(sec)
        u32(n)
        if not n:
            return bytes(out)
        if not (0 <= np.min(nanosec) and np.max(nanosec) < 2 ** 32
                and -2 ** 31 <= np.min(sec) and np.max(sec) < 2 ** 31):
            raise ValueError('time_from_start: sec or nanosec out of the int32/uint32 range')
        values = [np.asarray(v, dtype=float).reshape(n, -1) for v in
                  (positions, velocities, accelerations)]
        counts = (*(v.shape[1] for v in values), 0)
        j = 0
        while j < n:
            pad(4)
            fields = _point_fields(((len(out) - 4) % 8, counts))
            m = n - j if fields.repeats else 1
            table = np.zeros(m, fields.dtype)
            for i, count in enumerate(counts):
                table[f'count{i}'] = count
                if count:
                    table[f'values{i}'] = values[i][j:j + m]
            table['sec'] = sec[j:j + m]
            table['nanosec'] = nanosec[j:j + m]
            out.extend(table.tobytes())
            j += m
        return bytes(out)


class _PointFields:
    """One JointTrajectoryPoint starting at alignment ``start`` (mod 8) with these
    sequence lengths: its ``size`` in bytes and its numpy ``dtype`` (a run of such
    points is one array, read or written at once)."""

    def __init__(self, start: int, counts: tuple[int, int, int, int]):
        self.counts = counts
        off, fields = start, []
        for i, n in enumerate(counts):
            off += -off % 4
            fields.append((f'count{i}', '<u4', off - start))
            off += 4
            if n:                    # the serializer aligns only written doubles
                off += -off % 8
                fields.append((f'values{i}', ('<f8', (n,)), off - start))
                off += 8 * n
        off += -off % 4
        fields += [('sec', '<i4', off - start), ('nanosec', '<u4', off - start + 4)]
        off += 8
        self.size = off - start
        names, formats, offsets = zip(*fields, strict=True)
        self.dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                               'itemsize': self.size})
        # the next point starts at the same alignment only if the size keeps it
        self.repeats = self.size % 8 == 0

    def read_run(self, buf: bytes, off: int, left: int) -> tuple[PointRun, int] | None:
        """The points alike from ``off`` on (at most ``left``) as one PointRun, and the
        offset after them; None if the first is not alike (or the layout does not
        repeat, or the buffer ends first)."""
        n = min(left, (len(buf) - off) // self.size) if self.repeats else 0
        if n < 1:
            return None
        table = np.frombuffer(buf, self.dtype, n, off)
        alike = np.ones(n, dtype=bool)
        for i, count in enumerate(self.counts):
            alike &= table[f'count{i}'] == count
        n = n if alike.all() else int(np.argmin(alike))
        if n < 1:
            return None
        table = table[:n]
        sequences = tuple(table[f'values{i}'].astype(float) if count else np.empty((n, 0))
                          for i, count in enumerate(self.counts))
        return (PointRun(table['sec'].astype(np.int64), table['nanosec'].astype(np.int64),
                         sequences), off + n * self.size)


_POINT_FIELDS: dict[tuple, _PointFields] = {}


def _point_fields(key: tuple[int, tuple[int, int, int, int]]) -> _PointFields:
    """The _PointFields of ``key`` = (alignment mod 8, sequence lengths), cached."""
    fields = _POINT_FIELDS.get(key)
    if fields is None:
        if len(_POINT_FIELDS) > 64:          # bounded: odd senders cannot grow it
            _POINT_FIELDS.clear()
        fields = _POINT_FIELDS[key] = _PointFields(*key)
    return fields


class _Malformed(Exception):
    """A raw buffer that does not parse: the caller deserializes it fully."""
