"""Tier 1: bringup tells the plant which readers to wait for (no ROS)."""
from __future__ import annotations

from rehab_bringup.nodes import plant_readers, plant_start_parameters


def test_output_feedback_readers_are_the_observer_and_the_reference():
    assert plant_readers('output_feedback', ['reference', 'controller', 'observer']) == {
        '/joint_states': 2}


def test_model_based_controller_also_reads_the_wrench_and_the_recorder_counts():
    assert plant_readers('model_based', ['reference', 'controller', 'recorder']) == {
        '/joint_states': 3, '/interaction_wrench': 2}


def test_start_parameters_name_the_nodes_and_the_readers():
    params = plant_start_parameters('state_feedback', ['reference', 'controller'])
    assert params == {'runtime.expect_ready': 'reference,controller',
                      'runtime.expect_readers': '/joint_states=2'}
