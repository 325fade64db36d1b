"""Tier 1: bringup tells every node how many readers its writers must match (no ROS)."""
from __future__ import annotations

import pytest

from rehab_bringup.nodes import graph_readers, plant_start_parameters
from rehab_config.errors import ConfigError
from rehab_node_base.readiness import parse_readers

OF_NODES = ['reference', 'controller', 'observer']


def test_output_feedback_lockstep_readers():
    # the observer reads the sensor, the reference the clock, the controller the
    # observer's estimate and the reference; the plant the commands
    assert graph_readers('output_feedback', 'sim', OF_NODES) == {
        '/joint_states': 1, '/clock': 1, '/observer/joint_states': 1, '/reference': 1,
        '/effort_controller/commands': 1}


def test_wall_clock_reference_takes_one_sample_instead_of_the_clock():
    readers = graph_readers('output_feedback', 'wall', OF_NODES)
    assert readers['/joint_states'] == 2 and '/clock' not in readers


def test_the_recorder_counts_as_one_more_reader_of_every_per_tick_topic():
    # the stall CI saw: the observer said ready when only the recorder's reader had
    # matched, and the controller's first sample was lost
    alone = graph_readers('output_feedback', 'sim', OF_NODES)
    recorded = graph_readers('output_feedback', 'sim', [*OF_NODES, 'recorder'])
    assert {t: recorded[t] - alone.get(t, 0) for t in recorded} == {
        '/joint_states': 1, '/clock': 1, '/observer/joint_states': 1, '/reference': 1,
        '/effort_controller/commands': 1, '/plant/ground_truth': 1,
        '/interaction_wrench': 1}


def test_on_the_wall_clock_the_recorder_reads_only_the_reference_over_dds():
    # the per-tick topics come from the writers' taps (rehab_node_base.tap)
    alone = graph_readers('output_feedback', 'wall', OF_NODES)
    recorded = graph_readers('output_feedback', 'wall', [*OF_NODES, 'recorder'])
    assert {t: n - alone.get(t, 0) for t, n in recorded.items()
            if n != alone.get(t, 0)} == {'/reference': 1}


def test_model_based_controller_also_reads_the_wrench():
    readers = graph_readers('model_based', 'sim', ['reference', 'controller'])
    assert readers['/interaction_wrench'] == 1 and readers['/joint_states'] == 1
    assert '/observer/joint_states' not in readers


def test_start_parameters_name_the_readers():
    params = plant_start_parameters('state_feedback', 'wall', ['reference', 'controller'])
    assert list(params) == ['runtime.expect_readers']
    assert parse_readers(params['runtime.expect_readers']) == {
        '/effort_controller/commands': 1, '/joint_states': 2, '/reference': 1}


@pytest.mark.parametrize('text', ['joint_states=2', '/joint_states=two', '/joint_states'])
def test_a_malformed_reader_list_is_a_named_config_error(text):
    with pytest.raises(ConfigError, match='runtime.expect_readers'):
        parse_readers(text)
