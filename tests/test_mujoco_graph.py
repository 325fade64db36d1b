"""The MuJoCo arm in the graph (tier 3); its contract duties are the robot side's,
tested once for every backend in tests/test_robot_contract.py.

``bringup.py --plant mujoco --mode output_feedback`` runs the real graph
against the driver node: in lockstep it gives offline ``simulate.py --plant mujoco``'s
summary (deterministic); on the wall clock it runs with no safety event.
"""
from __future__ import annotations

import pytest

from graphutil import (
    load_json,
    wait_no_processes,
    wall_clock_until_stable,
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
    """Stable with no safety stop, as test_graph's wall-clock test: real-time settings
    where permitted, and a second run only when the first did not keep time (next to
    two CPU hogs at the normal priority: 431 deadline misses in 3000 ticks, not stable)."""
    summary, attempts = wall_clock_until_stable(
        tmp_path, domain_id, ['--plant', 'mujoco', '--mode', 'output_feedback',
                              '--duration', '3'], timeout=180)
    assert load_json(tmp_path / f'run{len(attempts) - 1}' / 'plant.json')['plant'] == 'mujoco'
    assert attempts[-1]['stable'] and attempts[-1]['stops'] == [], attempts
    assert summary['timing']['period_ms']['p50'] == pytest.approx(1.0, abs=0.1)
