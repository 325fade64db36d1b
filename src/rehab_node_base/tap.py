"""The recorder's tap: a node hands the bytes it publishes on a per-tick topic to the
recorder through a ring in shared memory, not through a DDS reader (no rclpy import:
:class:`TappedPublisher` wraps the node's rclpy publisher).

Why: on the wall clock the per-tick writers keep only their newest sample, so a DDS
reader that is not scheduled when a sample arrives loses it for good, and the
recorder runs below the four real-time nodes.  A 30 s run lost 0 to 6 of 180 000
messages on the quiet machine and hundreds to thousands next to load
(docs/benchmarks/recorder.md), however its reader was configured
(docs/reference/clocks.md, "The recorder").  A ring holds the last
``slots`` messages (8 s at 1 kHz) for a recorder that is late, costs the writer one
copy of the bytes (no system call, no message to a seventh reader), and a message
it could not keep is counted by sequence number, not silent.

One ring per topic and writer: ``<tap_dir>/<topic>.<pid>-<n>.ring`` (the topic's
slashes as ``~``), so a node that bringup restarts writes a new ring beside
its dead predecessor's, and the reader reads both.  The writer holds a shared flock on
its ring while it lives (``rehab_node_base.stale_shm`` removes rings nobody holds).

Layout (little endian): a 64-byte header ``magic, version, slots, slot_bytes``, the
write count at offset 32; then ``slots`` slots of ``slot_bytes``: ``u32 length, u32 0,
i64 stamp ns`` and the payload.  Message k (from 1, like DDS sequence numbers) is in
slot ``(k - 1) % slots``; the writer stores the count after the slot, and an aligned
8-byte store is one instruction on x86-64 and aarch64, so the reader sees a count only
once its slots are written.  The reader copies slots and reads the count again: a slot
the writer may have overwritten meanwhile is dropped and counted as lost.
"""
from __future__ import annotations

import fcntl
import itertools
import mmap
import os
import struct
from pathlib import Path

from rehab_node_base.wall_clock import wall_ns

__all__ = ['TapWriter', 'TapReader', 'TapSet', 'TappedPublisher', 'tap_path', 'topic_of_ring',
           'RING_SUFFIX', 'SLOTS', 'SLOT_BYTES']

MAGIC = b'RHTAP01\0'
_HEADER = struct.Struct('<8sIII')        # magic, version, slots, slot_bytes
_COUNT = struct.Struct('<q')
_COUNT_OFFSET = 32
_HEADER_BYTES = 64
_SLOT_HEAD = struct.Struct('<IIq')        # length, 0, stamp ns
_NOT_KEPT = 0xFFFFFFFF                   # the length of a slot whose message was too long
SLOTS = 8192                             # 8 s of a 1 kHz topic
SLOT_BYTES = 512                         # our per-tick messages are 100-300 bytes
RING_SUFFIX = '.ring'


_RINGS_OPENED = itertools.count()


def tap_path(tap_dir: Path | str, topic: str) -> Path:
    """``/joint_states`` -> ``<tap_dir>/~joint_states.<pid>-<n>.ring``: a new file for
    every writer, also when a node is configured again in the same process."""
    return Path(tap_dir) / (f'{topic.replace("/", "~")}.{os.getpid()}-{next(_RINGS_OPENED)}'
                            f'{RING_SUFFIX}')


def topic_of_ring(path: Path) -> str:
    """The topic a ring file carries (inverse of :func:`tap_path`)."""
    stem = path.name[:-len(RING_SUFFIX)]
    return stem.rsplit('.', 1)[0].replace('~', '/')


class TapWriter:
    """One topic's ring, written by the one thread that publishes it.

    ``write(data, stamp_ns)`` costs one slice copy and two struct stores.  A message
    longer than a slot is not kept (``oversize`` counts it; the reader sees its
    sequence number skipped, a loss)."""

    def __init__(self, path: Path, slots: int = SLOTS, slot_bytes: int = SLOT_BYTES):
        self.path, self.slots, self.slot_bytes = Path(path), slots, slot_bytes
        self.payload_max = slot_bytes - _SLOT_HEAD.size
        size = _HEADER_BYTES + slots * slot_bytes
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH)            # alive while held
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        _HEADER.pack_into(self._mm, 0, MAGIC, 1, slots, slot_bytes)
        self.count = 0
        self.oversize = 0

    def write(self, data: bytes, stamp_ns: int) -> None:
        n = self.count + 1
        length = len(data)
        offset = _HEADER_BYTES + ((n - 1) % self.slots) * self.slot_bytes
        if length > self.payload_max:
            self.oversize += 1
            _SLOT_HEAD.pack_into(self._mm, offset, _NOT_KEPT, 0, stamp_ns)
        else:
            _SLOT_HEAD.pack_into(self._mm, offset, length, 0, stamp_ns)
            start = offset + _SLOT_HEAD.size
            self._mm[start:start + length] = data
        self.count = n
        _COUNT.pack_into(self._mm, _COUNT_OFFSET, n)

    def close(self) -> None:
        """The ring stays for the recorder to read to its end; only the lock goes."""
        if self._fd >= 0:
            self._mm.close()
            os.close(self._fd)
            self._fd = -1


class TapReader:
    """Reads one ring from where it last stopped.  ``lost``: messages it will never
    see (overwritten before it came, or longer than a slot)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.topic = topic_of_ring(self.path)
        # a shared flock while we read: a dead writer's ring is not stale to the cleaner
        # (rehab_node_base.stale_shm) until we have read it to its end
        self._fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_SH)
            self._mm = mmap.mmap(self._fd, 0, access=mmap.ACCESS_READ)
            magic, _version, self.slots, self.slot_bytes = _HEADER.unpack_from(self._mm, 0)
            if magic != MAGIC or len(self._mm) < _HEADER_BYTES + self.slots * self.slot_bytes:
                self._mm.close()
                raise ValueError(f'{self.path}: not a tap ring')
        except BaseException:
            os.close(self._fd)
            raise
        self.next = 1            # sequence number of the next message to read
        self.lost = 0

    def _count(self) -> int:
        return _COUNT.unpack_from(self._mm, _COUNT_OFFSET)[0]

    def read(self) -> list[tuple[int, int, bytes]]:
        """Every message written since the last read: (stamp ns, sequence, bytes)."""
        count = self._count()
        first = self.next
        if count < first:
            return []
        if count - first >= self.slots:                  # overwritten before we came
            self.lost += count - self.slots + 1 - first
            first = count - self.slots + 1
        mm, slots, slot_bytes = self._mm, self.slots, self.slot_bytes
        payload_max = slot_bytes - _SLOT_HEAD.size
        out = []
        for seq in range(first, count + 1):
            offset = _HEADER_BYTES + ((seq - 1) % slots) * slot_bytes
            length, _zero, stamp = _SLOT_HEAD.unpack_from(mm, offset)
            if length > payload_max:
                continue                                 # not kept; counted below
            start = offset + _SLOT_HEAD.size
            out.append((stamp, seq, mm[start:start + length]))
        # slots the writer reused (or is reusing, for its next message) while we
        # copied them
        unsafe_upto = self._count() + 1 - slots
        if unsafe_upto >= first:
            out = [m for m in out if m[1] > unsafe_upto]
        self.lost += (count - first + 1) - len(out)
        self.next = count + 1
        return out

    def close(self) -> None:
        self._mm.close()
        os.close(self._fd)


class TapSet:
    """Every ring of ``topics`` in ``tap_dir``; :meth:`scan` opens rings that appeared
    (a restarted node's) and :meth:`read` returns what all of them hold, by topic."""

    def __init__(self, tap_dir: Path | str, topics: list[str]):
        self.tap_dir, self.topics = Path(tap_dir), set(topics)
        self.readers: dict[Path, TapReader] = {}

    @classmethod
    def of(cls, tap_dir: str, topics: str) -> TapSet:
        """From ``runtime.tap_dir`` and ``runtime.tap_topics`` (comma-separated); no
        topics without a directory."""
        return cls(tap_dir, [t for t in topics.split(',') if t] if tap_dir else [])

    def scan(self) -> list[TapReader]:
        """Open the rings that appeared since the last scan; returns them."""
        new = []
        try:
            names = sorted(os.listdir(self.tap_dir))
        except FileNotFoundError:
            return new
        for name in names:
            path = self.tap_dir / name
            if not name.endswith(RING_SUFFIX) or path in self.readers:
                continue
            if topic_of_ring(path) not in self.topics:
                continue
            try:
                reader = TapReader(path)
            except (OSError, ValueError):
                continue            # still being created: the next scan takes it
            self.readers[path] = reader
            new.append(reader)
        return new

    def read(self) -> list[tuple[str, int, int, bytes]]:
        """(topic, stamp ns, sequence, bytes) of every ring since the last read."""
        out = []
        for reader in self.readers.values():
            topic = reader.topic
            out.extend((topic, stamp, seq, data) for stamp, seq, data in reader.read())
        return out

    @property
    def lost(self) -> dict[str, int]:
        by_topic = dict.fromkeys(sorted(self.topics), 0)
        for reader in self.readers.values():
            by_topic[reader.topic] += reader.lost
        return by_topic

    def close(self) -> None:
        for reader in self.readers.values():
            reader.close()
        self.readers.clear()


class TappedPublisher:
    """An rclpy publisher that first copies what it publishes into a tap ring.  It
    takes the CDR bytes only (rehab_node_base.wire): rclpy's serialize_message returns
    rmw's size estimate, up to 8 bytes longer than the message, and those bytes on the
    wire or in a bag are refused by a strict reader (rosbags)."""

    def __init__(self, publisher, tap: TapWriter):
        self.publisher, self.tap = publisher, tap

    @classmethod
    def of(cls, publisher, tap_dir: Path | str) -> TappedPublisher:
        return cls(publisher, TapWriter(tap_path(tap_dir, publisher.topic_name)))

    def publish(self, data: bytes) -> None:
        if not isinstance(data, bytes):
            raise TypeError(f'{self.publisher.topic_name}: a tapped publisher takes the '
                            f'CDR bytes (rehab_node_base.wire), got {type(data).__name__}')
        self.tap.write(data, wall_ns())
        self.publisher.publish(data)

    def get_subscription_count(self) -> int:
        """The DDS readers and the tap's: what is published only where someone
        listens (the ground truth, the status) is still recorded."""
        return self.publisher.get_subscription_count() + 1

    def __getattr__(self, name):
        return getattr(self.publisher, name)
