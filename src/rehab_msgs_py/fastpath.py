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

__all__ = ['JointStateCodec', 'CommandCodec', 'TrajectoryCdr']

_CDR_LE = b'\x00\x01'            # encapsulation: CDR, little endian
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_TWO = struct.Struct('<2d')


def _align(offset: int, size: int) -> int:
    """Align a buffer offset; CDR aligns relative to the end of the 4-byte encapsulation."""
    return offset + (-(offset - 4) % size)


class _JointLayout:
    """Byte offsets of one JointState shape (names fixed; velocity/effort 0 or 2)."""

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
        for n in (2, n_vel, n_eff):
            off = _align(off, 4)
            self.counts.append((off, n))
            off += 4
            if n:                            # the serializer aligns only written doubles
                off = _align(off, 8)
                self.values.append(off)
                off += 16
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

    def encode(self, stamp_ns: int, position, velocity=None) -> bytes:
        layout = self.layouts[(0 if velocity is None else 2, 0)]
        buf = bytearray(layout.template)
        _STAMP.pack_into(buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _TWO.pack_into(buf, layout.values[0], float(position[0]), float(position[1]))
        if velocity is not None:
            _TWO.pack_into(buf, layout.values[1], float(velocity[0]), float(velocity[1]))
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
class TrajectoryCdr:
    """``trajectory_msgs/JointTrajectory`` (/reference) as raw little-endian CDR.

    The reference horizon is 100 points re-sent every 50 ticks; building 100
    JointTrajectoryPoint objects and reading them back costs milliseconds in Python,
    on the controller's critical path.  ``parse`` walks the buffer instead and returns
    ``(stamp_ns, frame_id, joint_names, points)`` with every point as
    ``(sec, nanosec, positions, velocities, accelerations, efforts)`` (tuples of
    floats), or None when the buffer is not well-formed little-endian CDR of this type
    (truncated, a count larger than the buffer, a string without its NUL or not
    UTF-8): the caller then deserializes fully.  It checks structure only; the values
    are validated by the caller, as for a typed message.
    A run of points with the same sequence lengths and alignment (a horizon) is read
    with one struct per point.  ``encode`` writes bytes that deserialize to exactly the
    intended message (tested), padding zeroed, no trailing bytes.
    """

    _I32_U32 = struct.Struct('<iI')

    @classmethod
    def parse(cls, buf: bytes):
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

        def doubles() -> tuple[float, ...]:
            nonlocal off
            n = u32()
            if not n:
                return ()
            off = _align(off, 8)
            if off + 8 * n > end:
                raise _Malformed
            values = struct.unpack_from(f'<{n}d', buf, off)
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
        points = []
        key = None        # (alignment, counts) of the previous point: the next is alike
        for _ in range(n_points):
            off = _align(off, 4)
            if key is not None and (off - 4) % 8 == key[0]:
                layout, size, count_index = _point_layout(key)
                if off + size <= end:
                    point = layout.unpack_from(buf, off)
                    if all(point[i] == n for i, n in zip(count_index, key[1], strict=True)):
                        points.append(_point_values(point, key))
                        off += size
                        continue
            start = off
            positions, velocities, accelerations, efforts = \
                doubles(), doubles(), doubles(), doubles()
            off = _align(off, 4)
            p_sec, p_nsec = cls._I32_U32.unpack_from(buf, off)
            off += 8
            points.append((p_sec, p_nsec, positions, velocities, accelerations, efforts))
            key = ((start - 4) % 8, (len(positions), len(velocities), len(accelerations),
                                     len(efforts)))
        if off > end:
            return None
        # Bytes after the data are ignored, as the full deserializer ignores them
        # (rclpy's serialize_message returns the rmw's longer size estimate).
        return sec * 1_000_000_000 + nsec, frame_id, names, points

    @classmethod
    def encode(cls, stamp: tuple[int, int], joint_names: Sequence[str], points) -> bytes:
        """``points``: (sec, nanosec, positions, velocities, accelerations) per point
        (no efforts); the stamp as (sec, nanosec); empty frame_id."""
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

        def doubles(values) -> None:
            u32(len(values))
            if len(values):
                pad(8)
                out.extend(struct.pack(f'<{len(values)}d', *values))

        out.extend(cls._I32_U32.pack(*stamp))
        string('')
        u32(len(joint_names))
        for name in joint_names:
            string(name)
        u32(len(points))
        for p_sec, p_nsec, positions, velocities, accelerations in points:
            pad(4)        # one struct per point, with the alignment padding in it
            key = ((len(out) - 4) % 8, (len(positions), len(velocities),
                                        len(accelerations), 0))
            out.extend(_point_layout(key)[0].pack(len(positions), *positions,
                                               len(velocities), *velocities,
                                               len(accelerations), *accelerations,
                                               0, p_sec, p_nsec))
        return bytes(out)


_POINT_LAYOUTS: dict[tuple, tuple[struct.Struct, int, tuple[int, ...]]] = {}


def _point_layout(key: tuple[int, tuple[int, int, int, int]]):
    """One JointTrajectoryPoint starting at alignment ``key[0]`` (mod 8) with these
    sequence lengths, as one struct: (Struct, size in bytes, index of each count)."""
    layout = _POINT_LAYOUTS.get(key)
    if layout is None:
        start, counts = key
        fmt, off, index, n_fields = ['<'], start, [], 0
        for n in counts:
            fmt.append('x' * (-off % 4))
            off += -off % 4
            fmt.append('I')
            index.append(n_fields)
            off += 4
            n_fields += 1
            if n:
                fmt.append('x' * (-off % 8) + f'{n}d')
                off += -off % 8 + 8 * n
                n_fields += n
        fmt.append('x' * (-off % 4) + 'iI')
        off += -off % 4 + 8
        if len(_POINT_LAYOUTS) > 64:          # bounded: odd senders cannot grow it
            _POINT_LAYOUTS.clear()
        layout = _POINT_LAYOUTS[key] = (struct.Struct(''.join(fmt)), off - start,
                                        tuple(index))
    return layout


def _point_values(point: tuple, key):
    """(sec, nanosec, positions, velocities, accelerations, efforts) of an unpacked
    point."""
    seqs, i = [], 0
    for n in key[1]:
        seqs.append(point[i + 1:i + 1 + n])
        i += 1 + n
    return (point[-2], point[-1], *seqs)


class _Malformed(Exception):
    """A raw buffer that does not parse: the caller deserializes it fully."""
