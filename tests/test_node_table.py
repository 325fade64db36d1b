"""Tier 1: bringup tells the plant which readers to wait for (no ROS)."""
from __future__ import annotations

from rehab_bringup.nodes import plant_readers, plant_start_parameters


def test_output_feedback_lockstep_readers_are_the_observer_and_the_reference_on_clock():
    assert plant_readers('output_feedback', 'sim', ['reference', 'controller', 'observer']) \
        == {'/joint_states': 1, '/clock': 1}


def test_wall_clock_reference_takes_one_sample_instead_of_the_clock():
    assert plant_readers('output_feedback', 'wall', ['reference', 'controller', 'observer']) \
        == {'/joint_states': 2}


def test_model_based_controller_also_reads_the_wrench_and_the_recorder_reads_all():
    assert plant_readers('model_based', 'sim', ['reference', 'controller', 'recorder']) == {
        '/clock': 2, '/joint_states': 2, '/interaction_wrench': 2, '/plant/ground_truth': 1}


def test_start_parameters_name_the_nodes_and_the_readers():
    params = plant_start_parameters('state_feedback', 'wall', ['reference', 'controller'])
    assert params == {'runtime.expect_ready': 'reference,controller',
                      'runtime.expect_readers': '/joint_states=2'}
