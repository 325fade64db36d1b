"""Tier 1: the controller's input pairing by stamp and the reference horizon (no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from rehab_controller.input_sync import InputSync, ReferenceHorizon

DT = 1_000_000     # ns
NEEDS = {'state'}


def horizon(first: int, n: int, origin: int = 0):
    """Points first..first+n-1 whose position is (k, -k): easy to check which one came."""
    ticks = np.arange(first, first + n)
    pos = np.stack([ticks, -ticks], axis=1).astype(float)
    return origin, ticks, pos, np.zeros((n, 2)), np.zeros((n, 2))


def tick_of(step) -> int:
    return int(step[2]['reference'].position_rad[0])


def test_lockstep_waits_for_the_reference_point_of_the_states_tick():
    sync = InputSync(NEEDS, lockstep=True, dt_ns=DT)
    assert sync.add(0, 'state', 's0') == []                     # no horizon yet
    steps = sync.add_reference(*horizon(0, 100))
    assert [(s[0], s[1], s[2]['state']) for s in steps] == [(0, 0, 's0')]
    assert tick_of(steps[0]) == 0
    steps = sync.add(7 * DT, 'state', 's7')
    assert [s[1] for s in steps] == [7] and tick_of(steps[0]) == 7


def test_lockstep_releases_every_waiting_state_in_order_when_the_horizon_arrives():
    sync = InputSync(NEEDS, True, DT)
    sync.add_reference(*horizon(0, 2))                         # covers ticks 0, 1
    assert [s[1] for s in sync.add(0, 'state', 0)] == [0]
    assert [s[1] for s in sync.add(DT, 'state', 1)] == [1]
    assert sync.add(2 * DT, 'state', 2) == []                  # tick 2 not held yet
    assert sync.add(3 * DT, 'state', 3) == []
    assert [s[1] for s in sync.add_reference(*horizon(2, 100))] == [2, 3]


def test_overlapping_horizons_keep_points_not_yet_used():
    sync = InputSync(NEEDS, True, DT)
    sync.add_reference(*horizon(0, 100))
    sync.add(0, 'state', 0)
    sync.add_reference(*horizon(50, 100))                      # resent ahead, overlapping
    assert [tick_of(s) for s in sync.add(DT, 'state', 1)] == [1]
    assert 0 not in sync.horizon.points                        # used ones are pruned


def test_lockstep_pairs_the_wrench_by_stamp_for_the_model_based_law():
    sync = InputSync({'state', 'wrench'}, True, DT)
    sync.add_reference(*horizon(0, 100))
    assert sync.add(5 * DT, 'state', 's') == []
    steps = sync.add(5 * DT, 'wrench', 'f')
    assert len(steps) == 1 and steps[0][2]['wrench'] == 'f' and steps[0][2]['state'] == 's'


def test_lockstep_drops_older_incomplete_stamps_once_a_newer_one_completes():
    counters = {}
    sync = InputSync({'state', 'wrench'}, True, DT, counters)
    sync.add_reference(*horizon(0, 100))
    sync.add(1 * DT, 'state', 'lost wrench')
    sync.add(2 * DT, 'state', 's2')
    assert [s[1] for s in sync.add(2 * DT, 'wrench', 'f2')] == [2]
    assert counters == {'incomplete_ticks_dropped': 1} and sync.pending == {}


def test_lockstep_bounds_the_stamps_waiting_for_a_partner():
    counters = {}
    sync = InputSync({'state', 'wrench'}, True, DT, counters, max_pending=3)
    for k in range(10):
        sync.add(k * DT, 'state', k)
    assert len(sync.pending) == 3 and counters['incomplete_ticks_dropped'] == 7


def test_realtime_uses_the_point_of_the_samples_tick_or_counts_the_nearest():
    counters = {}
    origin = 10**18
    sync = InputSync(NEEDS, lockstep=False, dt_ns=DT, counters=counters)
    assert sync.add(origin, 'state', 's') == []                # no horizon yet
    assert counters == {'ticks_without_reference': 1}
    sync.add_reference(*horizon(0, 100, origin))
    assert tick_of(sync.add(origin + 3 * DT, 'state', 's')[0]) == 3
    late = sync.add(origin + 150 * DT, 'state', 's')            # the horizon fell behind
    assert late[0][1] == 150 and tick_of(late[0]) == 99
    assert counters['ticks_with_older_reference'] == 1


def test_a_new_origin_starts_the_horizon_afresh():
    h = ReferenceHorizon(DT)
    h.add(*horizon(0, 10, origin=0))
    h.add(*horizon(0, 10, origin=5 * DT))
    assert h.origin_ns == 5 * DT and h.tick_of(7 * DT) == 2


def test_unknown_input_kind_and_missing_state_are_named_errors():
    with pytest.raises(ValueError, match='state'):
        InputSync({'wrench'}, True, DT)
    with pytest.raises(ValueError, match='kind'):
        InputSync(NEEDS, True, DT).add(0, 'wrench', None)
