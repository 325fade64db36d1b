"""Tier 3: the operator console (scripts/estop.py) against a running graph.

No ``ros2`` command line exists here, so the e-stop and the nodes' states must be
reachable from a script: ``status`` lists every managed node active, ``engage`` stops
the arm through every node that reads /rehab/estop, ``reset`` releases it at rest.
"""
from __future__ import annotations

import time

import pytest

from graphutil import load_json, run_script, start_bringup_until_running, stop

pytestmark = pytest.mark.graph


def console(action: str, domain_id: int) -> str:
    result = run_script('estop.py', [action, '--domain-id', domain_id, '--wait', '3'],
                        domain_id, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def test_the_console_shows_the_states_engages_and_resets_the_estop(tmp_path, domain_id):
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    proc = start_bringup_until_running(run_dir, domain_id,
                                       ['--summary-json', summary_path])
    try:
        states = console('status', domain_id)
        for node in ('plant', 'controller', 'observer', 'reference'):
            assert any(line.split()[:2] == [node, 'active'] for line in states.splitlines()), \
                states
        engaged = console('engage', domain_id)
        assert 'plant' in engaged and 'controller' in engaged, engaged
        time.sleep(2.0)                       # the stop brings the arm to rest
        assert 'ERROR: emergency stop' in console('status', domain_id)
        answers = console('reset', domain_id)
        assert '/plant/reset_estop: done' in answers, answers
    finally:
        stop(proc, str(run_dir))
    plant = load_json(run_dir / 'plant.json')
    assert [e['kind'] for e in plant['safety_events']][:1] == ['estop']
    assert plant['estop_ticks'] > 0
