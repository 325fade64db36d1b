"""The recorder's count of DDS sequence gaps (rehab_recording.sink).

A reliable reader delivers in order: a sample that DDS had to repair is taken together
with the later ones it held back, but its receipt time is later than theirs, and the
recorder writes each batch in receipt order.  Such a late sample fills a gap; it is no
loss.  Counted as one (before this), one repaired sample on each of two topics made a
complete lockstep bag report ``dropped == 4`` (seen once in tests/test_reproduce.py).
"""
from __future__ import annotations

from types import SimpleNamespace

from rclpy.serialization import serialize_message

from rehab_msgs_py import topics
from rehab_recording.topic_table import TOPIC_TABLE
from sinkutil import unit_sink

INDEX = next(i for i, t in enumerate(TOPIC_TABLE) if t.name == topics.JOINT_STATES)
T0 = 10**18


def _one_publisher(sink) -> None:
    """The graph shows one writer of /joint_states: its sequence numbers are tracked."""
    info = SimpleNamespace(qos_profile=topics.QOS_DATA, topic_type_hash='')
    sink.snapshot_publishers(lambda name: [info] if name == topics.JOINT_STATES else [])


def _message(seq: int, received_ms: float) -> tuple:
    data = serialize_message(topics.joint_state_msg(seq * 1_000_000, [0.1, 0.2]))
    return (T0 + int(received_ms * 1e6), INDEX, seq, data)


def _gaps(sink) -> tuple[int, int]:
    stats = sink.stats()
    return stats['sequence_gaps'][topics.JOINT_STATES], stats['late_fills'][topics.JOINT_STATES]


def test_a_repaired_sample_received_after_later_ones_is_no_gap(tmp_path):
    sink = unit_sink(tmp_path / 'bag')
    _one_publisher(sink)
    # 5 and 6 arrive at 5 ms and wait for 4, repaired at 7 ms: one take holds all three
    batch = [_message(1, 1), _message(2, 2), _message(3, 3),
             _message(4, 7), _message(5, 5), _message(6, 6), _message(7, 8)]
    sink.write_batch(batch, None)
    assert sink.dropped() == 0
    assert _gaps(sink) == (0, 1)
    assert sink.written[topics.JOINT_STATES] == 7
    sink.close({})


def test_a_lost_sample_is_a_gap_and_a_late_one_fills_it_in_a_later_batch(tmp_path):
    sink = unit_sink(tmp_path / 'bag')
    _one_publisher(sink)
    sink.write_batch([_message(1, 1), _message(2, 2), _message(4, 4), _message(7, 7)], None)
    assert sink.dropped() == 3            # 3, 5 and 6 not received
    assert _gaps(sink) == (3, 0)
    assert any('not received yet' in line for line in sink.logger.lines)
    sink.write_batch([_message(5, 9), _message(8, 8)], None)   # 5 repaired at last
    assert sink.dropped() == 2
    assert _gaps(sink) == (2, 1)
    sink.close({})
