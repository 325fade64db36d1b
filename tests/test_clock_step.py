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


class _FakeHandle:
    """A raw subscription's handle that holds ``messages`` (data, info) to take."""

    def __init__(self, messages):
        self.messages = list(messages)

    def __enter__(self):
        return self

    def __exit__(self, *_exc):
        return False

    def take_message(self, _cls, _raw):
        return self.messages.pop(0) if self.messages else None


@pytest.mark.parametrize('step_ns', [1_000_000_000, -1_000_000_000])
def test_recorder_receive_times_do_not_follow_a_step_between_receipt_and_take(monkeypatch,
                                                                               step_ns):
    """DDS stamped the receipt before the system clock stepped, the take comes after:
    the bag's receive time stays within the time since the previous take."""
    from types import SimpleNamespace

    from rehab_node_base.wall_clock import wall_ns
    from rehab_recording import taker
    from rehab_recording.topic_table import TOPIC_TABLE
    received = time.time_ns() - 2_000_000                 # 2 ms ago, before the step
    sub = SimpleNamespace(handle=_FakeHandle([(b'x', {'received_timestamp': received,
                                                      'publication_sequence_number': 7})]))
    previous_take = wall_ns() - 5_000_000
    real = time.time_ns
    monkeypatch.setattr(taker.time, 'time_ns', lambda: real() + step_ns)   # the step
    (stamp, index, seq, data), = taker.take_all([(0, TOPIC_TABLE[0], sub)], previous_take)
    assert (index, seq, data) == (0, 7, b'x')
    assert previous_take <= stamp <= wall_ns()            # not 1 s off
