"""Tier 1: the controller's input pairing by stamp (no ROS)."""
from __future__ import annotations

import pytest

from rehab_controller.input_sync import InputSync

NEEDS = {'state', 'reference'}


def test_lockstep_steps_only_when_every_input_of_one_stamp_is_there():
    sync = InputSync(NEEDS, lockstep=True)
    assert sync.add(1000, 'state', 's0') is None
    assert sync.add(2000, 'reference', 'r1') is None          # another stamp: no pair
    assert sync.add(1000, 'reference', 'r0') == {'state': 's0', 'reference': 'r0'}
    assert sync.add(2000, 'state', 's1') == {'state': 's1', 'reference': 'r1'}
    assert sync.pending == {}


def test_lockstep_order_of_arrival_does_not_matter():
    a, b = InputSync(NEEDS, True), InputSync(NEEDS, True)
    a.add(5, 'state', 1)
    b.add(5, 'reference', 2)
    assert a.add(5, 'reference', 2) == b.add(5, 'state', 1) == {'state': 1, 'reference': 2}


def test_lockstep_drops_older_incomplete_stamps_once_a_newer_one_completes():
    counters = {}
    sync = InputSync(NEEDS, True, counters)
    sync.add(1, 'state', 'lost reference')
    sync.add(2, 'state', 's2')
    assert sync.add(2, 'reference', 'r2') == {'state': 's2', 'reference': 'r2'}
    assert counters == {'incomplete_ticks_dropped': 1}
    assert sync.pending == {}


def test_lockstep_bounds_the_stamps_waiting_for_a_partner():
    counters = {}
    sync = InputSync(NEEDS, True, counters, max_pending=3)
    for stamp in range(10):
        sync.add(stamp, 'state', stamp)
    assert len(sync.pending) == 3 and min(sync.pending) == 7
    assert counters['incomplete_ticks_dropped'] == 7


def test_three_inputs_for_the_model_based_law():
    sync = InputSync({'state', 'reference', 'wrench'}, True)
    assert sync.add(7, 'state', 's') is None
    assert sync.add(7, 'wrench', 'f') is None
    assert sync.add(7, 'reference', 'r') == {'state': 's', 'reference': 'r', 'wrench': 'f'}


def test_realtime_steps_on_each_state_with_the_newest_reference_not_newer():
    counters = {}
    sync = InputSync(NEEDS, lockstep=False, counters=counters)
    assert sync.add(1, 'state', 's1') is None            # no reference yet
    assert counters == {'ticks_without_reference': 1}
    sync.add(1, 'reference', 'r1')
    sync.add(0, 'reference', 'r0 (older, arrives late)')  # never replaces a newer one
    assert sync.add(1, 'state', 's1') == {'state': 's1', 'reference': 'r1'}
    assert sync.add(2, 'state', 's2') == {'state': 's2', 'reference': 'r1'}
    assert counters == {'ticks_without_reference': 1, 'ticks_with_older_reference': 1}


def test_unknown_input_kind_and_missing_state_are_named_errors():
    with pytest.raises(ValueError, match='state'):
        InputSync({'reference'}, True)
    with pytest.raises(ValueError, match='kind'):
        InputSync(NEEDS, True).add(0, 'wrench', None)
