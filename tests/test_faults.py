"""Tier 3: kill -9 of a node mid-run; the plant stops the arm by itself.

With the default category-1 stop, the plant's command watchdog fires (for a dead
controller directly; for a dead observer once the controller, without measurements,
stops commanding) and the plant brakes with its own law to rest, then holds.

The nodes are started one by one (not through bringup, which would stop them all
as soon as one dies) so the reaction of the survivors can be observed.  Reaction
times are printed, not asserted (correctness, not speed): the figures for the README
come from bench/benchmark_graph.py.
"""
from __future__ import annotations

import json
import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray

from graphutil import (
    RosTester,
    diagnostics_of,
    interrupt,
    kill_9,
    processes_mentioning,
    start_bringup_until_running,
    start_node,
    stop,
    wait_for_bytes,
)
from rehab_analysis.graph_log import load_tick_log
from rehab_bringup.lifecycle import LifecycleManager
from rehab_bringup.nodes import module_of, plant_start_parameters
from rehab_config.schema import load_config
from rehab_msgs_py import topics
from rehab_safety.events import exit_code_for, safety_report

pytestmark = pytest.mark.graph
NODES = {name: module_of(name) for name in ('reference', 'observer', 'controller', 'plant')}


def _start_graph(tmp_path, domain_id: int, tester: RosTester):
    """The four node processes, brought up by bringup's lifecycle manager from the
    tester's node: configured, then activated in order, the plant (time) last."""
    # the default category-1 stop: the plant's own controlled stop is what is tested
    names = ('reference', 'observer', 'controller')
    common = {'runtime.clock': 'wall', 'runtime.log_dir': str(tmp_path),
              'run.duration_s': 20.0, 'run.gains': 'deployment', 'runtime.autostart': 'false',
              **plant_start_parameters('output_feedback', 'wall', names)}
    procs = {name: start_node(NODES[name], domain_id, dict(common))
             for name in (*names, 'plant')}
    try:
        LifecycleManager(tester.node, tester.spin_for).bring_up(procs)
    except Exception:
        for proc in procs.values():
            interrupt(proc)
        raise
    return procs


def _plant_tick(diagnostics: list) -> int:
    """The plant's tick in its newest /diagnostics (published once a second)."""
    return int(diagnostics_of(diagnostics, 'plant').get('tick', 0))


@pytest.mark.parametrize('victim', ['controller', 'observer'])
def test_kill_9_of_a_node_leads_to_the_plants_own_controlled_stop(tmp_path, victim, domain_id):
    tester = RosTester(domain_id)
    diagnostics = tester.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
    procs = _start_graph(tmp_path, domain_id, tester)
    try:
        # conditions, not sleeps: 2 s of control before the kill, 1 s after it
        assert tester.spin_until(lambda: _plant_tick(diagnostics) >= 2000, 120.0), \
            f'the plant did not run: {diagnostics_of(diagnostics, "plant")}'
        for name, proc in procs.items():
            assert proc.poll() is None, f'{name} exited early'
        procs[victim].send_signal(signal.SIGKILL)
        procs[victim].wait(timeout=5)
        killed_at = _plant_tick(diagnostics)
        assert tester.spin_until(lambda: _plant_tick(diagnostics) >= killed_at + 1000, 60.0)
        survivors = {n: p for n, p in procs.items() if n != victim}
        for name, proc in survivors.items():
            assert proc.poll() is None, f'{name} must survive the death of {victim}'
    finally:
        for name in ('plant', 'controller', 'observer', 'reference'):
            interrupt(procs[name])
        tester.close()
    assert not processes_mentioning(str(tmp_path))
    cfg = load_config()
    log = load_tick_log(tmp_path, 'plant')
    stats = json.loads((tmp_path / 'plant.json').read_text())
    n = stats['ticks_completed']
    stopped, t_s = log['plant_stop'][:n], log['t_s'][:n]
    q, v = log['position_rad'][:n], log['velocity_radps'][:n]
    latency = log['command_latency_ms'][:n]
    last_answered = int(np.flatnonzero(np.isfinite(latency))[-1])
    assert stopped[-1], 'the plant does not hold the arm at the end'
    # the onset: where the final run of the plant's own stop began.  Not "the tick after
    # the last answered sample": under load a watchdog stop can begin before the kill,
    # and a command answering a sample from before it arrives late (logged with its
    # latency, ignored by the stop: late_commands); seen at load 4-6.
    onset = int(np.flatnonzero(~stopped)[-1]) + 1
    # by design, not by timing: once the watchdog stop began, only a command answering
    # a sample taken after it may release it (rehab_robot.robot_run), and a dead node's
    # controller can send none, so the plant's own stop holds every tick to the end
    assert n - onset >= 500, (n, onset)       # 1000 ticks waited after the kill
    assert onset <= last_answered + 1 + cfg.safety.command_timeout_ticks + 1, \
        (onset, last_answered)                # it began within the watchdog's timeout
    print(f'kill -9 {victim}: the plant\'s own stop {onset - last_answered} ticks after '
          f'the last answered sample; late commands ignored: {stats["late_commands"]}')
    # the controlled stop: braked to rest within stop_time_s, inside the limits, held
    stop = stats['stop']
    assert stop['started_s'] == pytest.approx(t_s[onset])
    assert stop['phase'] == 'hold' and stop['rest_reached_s'] is not None, stop
    assert stop['rest_reached_s'] - stop['started_s'] <= cfg.safety.stop.stop_time_s
    assert np.all(np.abs(q[onset:]) <= cfg.safety.position_limit_rad)
    assert np.all(np.abs(v[onset:]) <= cfg.safety.velocity_limit_radps)
    held = t_s >= stop['rest_reached_s']
    assert np.max(np.abs(q[held] - q[held][0])) < 0.05          # held where it stopped
    # the summary (bringup builds it the same way) names the stop
    ctrl_path = tmp_path / 'controller.json'
    ctrl = json.loads(ctrl_path.read_text()) if ctrl_path.exists() else None
    report = safety_report(ctrl, stats)
    assert report['verdict'] == 'safety event' and exit_code_for(report) == 3
    assert report['watchdog_trips']['plant_command'] >= 1
    assert [e for e in report['events'] if e['side'] == 'plant'
            and e['kind'] == 'command_watchdog' and e['t_s'] == pytest.approx(t_s[onset])]
    if victim == 'observer':
        assert report['watchdog_trips']['controller_measurement'] >= 1


def test_recording_stays_readable_up_to_a_kill_9_of_a_node(tmp_path, domain_id):
    """bringup --record; kill -9 the controller mid-run: bringup exits 1 naming it, and
    the bag, closed by the recorder on the way down, holds the run up to the fault."""
    from rehab_recording.bag import read_bag
    run_dir, bag = tmp_path / 'run', tmp_path / 'bag'
    proc = start_bringup_until_running(run_dir, domain_id, ['--record', bag])
    try:
        wait_for_bytes(bag, 400_000, proc)                # about 1 s of lockstep (zstd)
        kill_9(str(run_dir), 'rehab_controller.node')
        _, stderr = proc.communicate(timeout=60)
    finally:
        stop(proc, str(run_dir))
    assert proc.returncode == 1 and 'node "controller"' in stderr, stderr
    assert not processes_mentioning(str(run_dir))
    run = read_bag(bag)
    ticks = run.topic_counts['/plant/ground_truth']
    assert ticks > 500                                  # > 0.5 s of lockstep recorded
    # The plant sends tick k's ground truth once command k-1 arrived.  Commands up to
    # k-2 are in the bag; command k-1 may be too, or the kill cut its delivery to the
    # recorder after the plant had it (a writer that is gone cannot repeat a sample;
    # seen in CI: 1244 commands, 1246 ground truths).
    assert run.topic_counts['/effort_controller/commands'] >= ticks - 2
    command_ticks = [stamp // 1_000_000 for stamp, _ in run.commands]
    assert command_ticks == list(range(len(command_ticks)))     # none lost on the way
    stamps = [s for s, *_ in run.ground_truth]
    assert stamps == sorted(stamps)

