"""A system clock that steps (issue 30, item 5): with the wall clock, an NTP step of
±1 s during a session must not stop it nor make every sample look stale.

The step is injected through the documented seam ``REHAB_TEST_CLOCK_STEP``
(rehab_node_base.wall_clock.system_ns): every node of the graph sees its system
time jump by the step some seconds after it started.
"""
from __future__ import annotations

import json
import time

import pytest

import graphutil
from graphutil import run_script, wait_no_processes


def test_steady_wall_clock_ignores_a_step_of_the_system_clock(monkeypatch):
    from rehab_node_base import wall_clock
    clock = wall_clock.SteadyWall()
    before = clock.now_ns()
    assert abs(before - time.time_ns()) < 50_000_000
    monkeypatch.setattr(wall_clock, '_STEP', (1_000_000_000, 0))   # +1 s, from now on
    assert abs(wall_clock.system_ns() - time.time_ns() - 1_000_000_000) < 50_000_000
    after = clock.now_ns()
    assert 0 <= after - before < 50_000_000           # the wall clock did not step
    assert abs(clock.step_ns() - 1_000_000_000) < 50_000_000    # ... but sees the step


def test_clock_step_seam_parses_and_names_its_variable():
    from rehab_node_base.wall_clock import parse_step
    assert parse_step('') is None
    assert parse_step('+1.0@8') == (1_000_000_000, 8_000_000_000)
    assert parse_step('-0.5@2.5') == (-500_000_000, 2_500_000_000)
    with pytest.raises(ValueError, match='REHAB_TEST_CLOCK_STEP'):
        parse_step('1s')


@pytest.mark.graph
@pytest.mark.parametrize('step_s', ['+1.0', '-1.0'])
def test_a_step_of_the_system_clock_does_not_stop_the_session(tmp_path, domain_id,
                                                             monkeypatch, step_s):
    # every node's system time steps 9 s after it started: during the 10 s run
    monkeypatch.setenv('REHAB_TEST_CLOCK_STEP', f'{step_s}@9')
    run_dir, summary_path = tmp_path / 'run', tmp_path / 's.json'
    result = run_script('bringup.py', ['--clock', 'wall', '--mode', 'output_feedback',
                                       '--duration', '10', '--settle', '1', '--quiet',
                                       '--domain-id', domain_id, '--run-dir', run_dir,
                                       '--summary-json', summary_path], domain_id,
                        timeout=240)
    assert wait_no_processes(str(run_dir)) == []
    # exit 0, or 3 for watchdog trips alone (a loaded 2-core machine); no stop
    graphutil.assert_run_ok(result, summary_path)
    summary = json.loads(summary_path.read_text())
    assert 'incomplete' not in summary
    for node, topic in (('controller', '/joint_states'), ('controller', '/observer/joint_states'),
                        ('observer', '/joint_states')):
        stats = json.loads((run_dir / f'{node}.json').read_text())
        # the step happened while the node ran, and it said so
        assert stats['counters'].get('system_clock_steps') == 1, (node, stats['counters'])
        # ... and did not make its samples look stale: a step of the clock they were
        # compared with would refuse every sample after it (thousands)
        assert stats['rejected'].get(topic, 0) < 20, (node, stats['rejected'])
    assert summary['safety']['counted']['controller']['system_clock_steps'] == 1
    controller = json.loads((run_dir / 'controller.json').read_text())
    assert controller['latency_ms']['p99'] < 100, controller['latency_ms']
