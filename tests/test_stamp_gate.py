"""Tier 1: the stamp gate (rehab_safety.stamps) and the label parser never lock out or crash."""
from __future__ import annotations

import pytest

from rehab_msgs_py.contract import parse_stamp_label
from rehab_msgs_py.errors import StampError
from rehab_safety.stamps import StampGate

MS = 1_000_000
WINDOW = 250 * MS


def test_one_stamp_an_hour_ahead_is_refused_and_the_real_stream_goes_on():
    gate = StampGate(WINDOW, '/joint_states')
    gate.check(0, 0)
    with pytest.raises(StampError, match='from our clock'):
        gate.check(3600 * 1000 * MS, 1 * MS)
    for k in range(1, 100):                       # every real sample still accepted
        gate.check(k * MS, k * MS)
    assert (gate.far_from_clock, gate.not_newer, gate.last_ns) == (1, 0, 99 * MS)


def test_duplicates_and_out_of_order_stamps_are_refused_and_counted():
    gate = StampGate(WINDOW, '/joint_states')
    gate.check(5 * MS, 5 * MS)
    for stamp in (5 * MS, 4 * MS):
        with pytest.raises(StampError, match='not newer'):
            gate.check(stamp, 5 * MS)
    assert gate.not_newer == 2


def test_a_bad_stamp_inside_the_window_blinds_for_at_most_the_window():
    gate = StampGate(WINDOW, '/joint_states')
    gate.check(WINDOW, 0)                          # spoofed: as far ahead as allowed
    refused = 0
    for k in range(1, 1000):
        try:
            gate.check(k * MS, k * MS)
        except StampError:
            refused += 1
    assert refused == WINDOW // MS                 # 250 samples, then the stream is back


def test_lockstep_gate_follows_the_stream_not_a_lagging_sim_clock():
    gate = StampGate(WINDOW, '/joint_states', against_clock=False)
    for k in range(2000):                          # sim clock stuck at 0 (no /clock yet)
        gate.check(k * MS, 0)
    other = StampGate(WINDOW, '/joint_states', against_clock=False)
    other.check(0, 1_800_000_000 * 1000 * MS)      # a node without use_sim_time: the
    other.check(MS, 1_800_000_000 * 1000 * MS)     # system clock is not the sim's
    with pytest.raises(StampError, match='last sample'):
        gate.check(3600 * 1000 * MS, 0)            # a jump ahead is still refused
    gate.check(2000 * MS, 0)                       # and the stream goes on
    with pytest.raises(StampError, match='not newer'):
        gate.check(2000 * MS, 0)


def test_a_clock_that_went_back_restarts_the_stream():
    gate = StampGate(WINDOW, '/joint_states')
    gate.check(10_000 * MS, 10_000 * MS)
    gate.check(0, 0)                               # a restarted simulation: sim time 0
    assert gate.last_ns == 0


@pytest.mark.parametrize('label', [
    'stamp_ns=' + '9' * 400, 'stamp_ns=-5', 'stamp_ns=abc', 'stamp_ns=', 'stamp_ns= 12',
    'stamp_ns=1_000', 'stamp_ns=+7', 'stamp_ns=9223372036854775808', 'stamp_ns=١٢'])
def test_malformed_stamp_labels_are_refused_with_value_error(label):
    with pytest.raises(ValueError, match='stamp_ns'):
        parse_stamp_label(label)


def test_stamp_labels_that_are_ros_times_are_read():
    assert parse_stamp_label('stamp_ns=9223372036854775807') == 2 ** 63 - 1
    assert parse_stamp_label('stamp_ns=0') == 0
    assert parse_stamp_label('other') is None
