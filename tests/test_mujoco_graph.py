"""The MuJoCo arm in the graph (tier 3); its contract duties are the robot side's,
tested once for every backend in tests/test_robot_contract.py.

``bringup.py --plant mujoco --mode output_feedback`` runs the real graph
against the driver node: in lockstep it gives offline ``simulate.py --plant mujoco``'s
summary (deterministic); on the wall clock it runs with no safety event.
"""
from __future__ import annotations

import pytest

from graphutil import (
    assert_run_ok,
    load_json,
    run_script,
    wait_no_processes,
)

# ------------------------------------------------------------------ the graph
SHORT = ['--duration', '1.5', '--settle', '0.5']


@pytest.mark.graph
@pytest.mark.parametrize('effects', ['ideal', 'realistic'])
def test_lockstep_mujoco_graph_reproduces_offline_mujoco(graph_matches_offline, effects):
    summary, run_dir = graph_matches_offline(['--mode', 'output_feedback', *SHORT, '--seed',
                                              '3', '--effects', effects, '--plant', 'mujoco'])
    assert summary['ticks'] == 1500 and summary['safety']['verdict'] == 'ok'
    assert load_json(run_dir / 'plant.json')['plant'] == 'mujoco'
    assert wait_no_processes(str(run_dir)) == []


@pytest.mark.graph
def test_wall_clock_mujoco_graph_runs_with_no_safety_event(tmp_path, domain_id):
    run_dir = tmp_path / 'run'
    result = run_script('bringup.py', ['--plant', 'mujoco', '--mode', 'output_feedback',
                                       '--clock', 'wall', '--duration', '3', '--quiet',
                                       '--domain-id', str(domain_id), '--run-dir',
                                       str(run_dir), '--summary-json',
                                       str(tmp_path / 'wall.json')], domain_id, timeout=180)
    assert_run_ok(result, tmp_path / 'wall.json')
    summary = load_json(tmp_path / 'wall.json')
    assert summary['stable'], summary
    assert summary['safety']['safe_stops'] == []
    assert summary['timing']['period_ms']['p50'] == pytest.approx(1.0, abs=0.1)
    assert wait_no_processes(str(run_dir)) == []
