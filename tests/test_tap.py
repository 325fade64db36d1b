"""Tier 1: the recorder's tap, a ring of a node's published bytes in shared memory
(rehab_node_base.tap; no ROS)."""
from __future__ import annotations

import fcntl
import os

import pytest

from rehab_node_base.stale_shm import remove_stale_fastdds_files
from rehab_node_base.tap import TapReader, TapSet, TapWriter, tap_path, topic_of_ring


def _messages(n: int, first: int = 1) -> list[bytes]:
    return [f'message {k}'.encode() * (1 + k % 3) for k in range(first, first + n)]


def test_a_ring_gives_back_each_message_with_its_stamp_and_a_sequence_from_one(tmp_path):
    writer = TapWriter(tmp_path / 'a.1-0.ring', slots=16, slot_bytes=64)
    reader = TapReader(writer.path)
    sent = _messages(5)
    for k, data in enumerate(sent):
        writer.write(data, 1000 + k)
    assert reader.read() == [(1000 + k, k + 1, data) for k, data in enumerate(sent)]
    assert reader.read() == []                      # nothing new
    writer.write(b'six', 2000)
    assert reader.read() == [(2000, 6, b'six')] and reader.lost == 0


def test_a_reader_that_comes_late_counts_what_was_overwritten(tmp_path):
    writer = TapWriter(tmp_path / 'a.1-0.ring', slots=8, slot_bytes=64)
    reader = TapReader(writer.path)
    for k, data in enumerate(_messages(13)):
        writer.write(data, k)
    got = reader.read()
    # 13 written into 8 slots: the first 5 are gone, and the oldest slot left is the
    # one the writer's next message takes, so it is not trusted either
    assert [seq for _t, seq, _d in got] == list(range(7, 14))
    assert reader.lost == 6 and len(got) + reader.lost == 13
    assert got[-1][2] == _messages(1, first=13)[0]


def test_slots_the_writer_reuses_while_the_reader_copies_are_dropped_and_counted(tmp_path):
    writer = TapWriter(tmp_path / 'a.1-0.ring', slots=8, slot_bytes=64)
    reader = TapReader(writer.path)
    for k in range(6):
        writer.write(b'old', k)
    counts = iter([6, 14])                           # the writer wrote 8 more meanwhile
    reader._count = lambda: next(counts)
    assert reader.read() == [] and reader.lost == 6
    del reader._count
    for k in range(8):
        writer.write(b'new', 100 + k)
    got = reader.read()
    assert [seq for _t, seq, _d in got] == list(range(8, 15))
    assert len(got) + reader.lost == 14


def test_a_message_longer_than_a_slot_is_a_counted_loss_not_a_torn_one(tmp_path):
    writer = TapWriter(tmp_path / 'a.1-0.ring', slots=8, slot_bytes=32)
    reader = TapReader(writer.path)
    writer.write(b'short', 1)
    writer.write(b'x' * 100, 2)
    writer.write(b'after', 3)
    assert writer.oversize == 1
    got = reader.read()
    assert [(seq, data) for _t, seq, data in got] == [(1, b'short'), (3, b'after')]
    assert reader.lost == 1


def test_a_file_that_is_not_a_ring_is_refused(tmp_path):
    path = tmp_path / 'a.1-0.ring'
    path.write_bytes(b'\0' * 4096)
    with pytest.raises(ValueError, match='not a tap ring'):
        TapReader(path)


def test_the_set_reads_a_restarted_writers_ring_beside_the_dead_ones(tmp_path):
    first = TapWriter(tap_path(tmp_path, '/joint_states'), slots=16, slot_bytes=64)
    other = TapWriter(tap_path(tmp_path, '/not_recorded'), slots=16, slot_bytes=64)
    taps = TapSet(tmp_path, ['/joint_states'])
    assert [r.topic for r in taps.scan()] == ['/joint_states']
    first.write(b'a', 1)
    first.write(b'b', 2)
    first.close()                                    # the node died ...
    other.write(b'z', 3)
    second = TapWriter(tap_path(tmp_path, '/joint_states'), slots=16, slot_bytes=64)
    second.write(b'c', 4)                            # ... and came back
    assert len(taps.scan()) == 1
    got = sorted(taps.read(), key=lambda m: m[1])
    assert [(topic, seq, data) for topic, _t, seq, data in got] == [
        ('/joint_states', 1, b'a'), ('/joint_states', 2, b'b'), ('/joint_states', 1, b'c')]
    assert taps.lost == {'/joint_states': 0}
    assert topic_of_ring(second.path) == '/joint_states'
    taps.close()


def test_a_ring_is_stale_only_once_its_writer_and_its_reader_let_it_go(tmp_path):
    tap_dir = tmp_path / 'rehab_tap_x'
    writer = TapWriter(tap_path(tap_dir, '/joint_states'), slots=4, slot_bytes=32)
    old = os.path.getmtime(writer.path) - 60
    os.utime(writer.path, (old, old))
    assert remove_stale_fastdds_files(tmp_path).removed == []       # the writer lives
    reader = TapReader(writer.path)
    writer.close()
    assert remove_stale_fastdds_files(tmp_path).removed == []       # read to its end first
    reader.close()
    os.utime(tap_dir, (old, old))
    assert remove_stale_fastdds_files(tmp_path).removed == [writer.path.name]
    assert not tap_dir.exists()


def test_the_writer_holds_a_shared_lock_so_a_reader_can_share_it(tmp_path):
    writer = TapWriter(tmp_path / 'a.1-0.ring', slots=4, slot_bytes=32)
    fd = os.open(writer.path, os.O_RDONLY)
    try:
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    finally:
        os.close(fd)
