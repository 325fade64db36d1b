"""Tier 3: the real graph, as OS processes talking over DDS (no mocks of rclpy)."""
from __future__ import annotations

import math
import signal

import pytest

from graphutil import (
    ROOT,
    assert_run_ok,
    kill_9,
    load_json,
    new_domain_id,
    realtime_permitted,
    run_script,
    start_bringup_until_running,
    stop,
    wait_no_processes,
    wall_clock_until_stable,
)
from rehab_bringup.nodes import module_of

pytestmark = pytest.mark.graph
SHORT = ['--duration', '1.5', '--settle', '0.5']


@pytest.mark.parametrize('mode', ['output_feedback', 'state_feedback', 'model_based'])
def test_lockstep_graph_reproduces_offline_simulation(graph_matches_offline, mode):
    summary, run_dir = graph_matches_offline(['--mode', mode, *SHORT, '--seed', '3'])
    assert summary['clock'] == 'sim'
    assert summary['ticks'] == 1500
    assert summary['timing']['stale_commands'] == 0
    assert summary['timing']['messages_rejected'] == 0
    assert wait_no_processes(str(run_dir)) == []


def test_lockstep_pinned_to_one_cpu_reproduces_offline_simulation(graph_matches_offline):
    """--cpus 0: every node process on CPU 0 (runtime.rt_cpus without real-time
    priority; issue 8); still the offline result, and each node says it took effect."""
    _, run_dir = graph_matches_offline(['--mode', 'output_feedback', *SHORT, '--seed', '3'],
                                       ['--cpus', '0'])
    for name in ('plant', 'reference', 'observer', 'controller'):
        log = (run_dir / f'{name}.log').read_text()
        assert "'rt_cpus': True" in log, (name, log[-2000:])


@pytest.mark.parametrize('latency_ms, mode', [(0.3, 'state_feedback'),
                                              (1.5, 'output_feedback')])
def test_lockstep_latency_emulation_matches_offline(graph_matches_offline, latency_ms, mode):
    graph_matches_offline(['--mode', mode, '--gains', 'deployment', *SHORT,
                           '--latency-ms', str(latency_ms)])


def test_wall_clock_graph_with_deployment_gains_stays_stable(tmp_path, domain_id):
    """Real time with the wall clock's default gains: the run is stable, with no safety
    stop.  A run that is not stable and also did not keep time (more than 1 % of the ticks
    missed their deadline or went without a command) met a stall of the shared machine:
    the watchdogs command 0 N m and the arm sinks.  Only then a second run is made, and
    that one must be stable.  A run that kept time and is not stable fails at once.
    Whether the loop keeps time is bench/benchmark_graph.py's to measure, not this
    test's: a loaded 2-core machine misses a few dozen deadlines in a 4 s run (CI, loaded:
    42 and 69) and the run is still stable.  Like a robot's control loop, the run has the
    wall clock's real-time settings where the OS permits them (bringup --realtime on; the
    other tests turn them off)."""
    summary, attempts = wall_clock_until_stable(
        tmp_path, domain_id, ['--duration', '4', '--settle', '2'])
    assert summary['clock'] == 'wall'
    assert summary['gains'] == 'deployment'     # the wall clock's default
    assert attempts[-1]['stable'] and attempts[-1]['stops'] == [], attempts


@pytest.mark.parametrize('victim', ['controller', 'observer'])
def test_killing_a_node_stops_bringup_naming_the_node(tmp_path, victim, domain_id):
    run_dir = tmp_path / 'run'
    proc = start_bringup_until_running(run_dir, domain_id)
    try:
        kill_9(str(run_dir), module_of(victim))
        _, stderr = proc.communicate(timeout=60)
    finally:
        stop(proc, str(run_dir))
    assert proc.returncode != 0
    assert f'node "{victim}"' in stderr, stderr
    assert wait_no_processes(str(run_dir)) == []


def test_bad_parameter_file_is_a_named_error_before_any_node_starts(tmp_path, domain_id):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    safety:\n      torque_limit_nm: [50.0, -1.0]\n')
    run_dir = tmp_path / 'run'
    result = run_script('bringup.py', ['--config', str(bad), '--duration', '1', '--settle',
                                       '0.5', '--domain-id', domain_id, '--run-dir', run_dir],
                        domain_id)
    assert result.returncode == 2
    assert 'safety.torque_limit_nm' in result.stderr
    assert 'positive' in result.stderr
    assert not list(run_dir.glob('*.log'))      # nothing was started


def test_node_started_alone_with_use_sim_time_runs_and_stops_cleanly(tmp_path, domain_id):
    """rclpy subscribes to /clock from inside Node.__init__ when use_sim_time is set,
    before RehabNode's own __init__ has run; the node must still start (it used to die
    with an AttributeError), publish its diagnostics and stop with exit code 0."""
    from diagnostic_msgs.msg import DiagnosticArray

    from graphutil import RosTester, start_node
    tester = RosTester(domain_id)
    proc = start_node('rehab_observer.node', domain_id,
                      {'use_sim_time': 'true', 'runtime.log_dir': str(tmp_path)})
    try:
        diagnostics = tester.collect(DiagnosticArray, '/diagnostics', 10)
        assert tester.spin_until(lambda: diagnostics or proc.poll() is not None,
                                 timeout=60)
        assert proc.poll() is None, proc.communicate()[0]
    finally:
        out = stop(proc, first=signal.SIGINT)
        tester.close()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


def test_node_started_alone_with_a_bad_parameter_exits_naming_it(tmp_path, domain_id):
    from graphutil import start_node
    bad = tmp_path / 'bad.yaml'
    bad.write_text('observer:\n  ros__parameters:\n    lambda1: [4.0]\n')
    proc = start_node('rehab_observer.node', domain_id, params_files=[
        ROOT / 'config' / 'rehab.yaml', ROOT / 'config' / 'scenarios.yaml', bad])
    try:
        out, _ = proc.communicate(timeout=60)
    finally:
        stop(proc, first=signal.SIGINT)
    assert proc.returncode == 2, out
    assert '[observer]' in out and 'observer.lambda1' in out, out


def test_external_driver_is_tracked_stably(tmp_path, domain_id):
    """bringup --plant external against a separately written 1 kHz driver process.

    Our nodes run --composed here: a 1 kHz Python driver plus three node processes
    saturate this 2-core machine (measured: a third of the commands then come late and
    the loop degrades), and this test is about the driver contract, not our layout.
    Both sides run under SCHED_FIFO where permitted, as a robot's control loop does:
    with two CPU hogs at normal priority the composed side otherwise answered 291 of
    6539 driver samples (p99 latency 32 ms) and the arm fell.
    """
    import subprocess

    from graphutil import PYTHON, _scheduler, graph_env
    priority = 10 if realtime_permitted() else None
    driver = subprocess.Popen([PYTHON, str(ROOT / 'examples' / 'minimal_driver.py'),
                               '--duration', '30', '--stats', str(tmp_path / 'driver.json')],
                              env=graph_env(domain_id), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True,
                              preexec_fn=_scheduler(priority))
    try:
        result = run_script('bringup.py', [
            '--plant', 'external', '--composed', '--clock', 'wall', '--duration', '5',
            '--settle', '3',
            '--quiet', '--domain-id', domain_id, '--run-dir', tmp_path / 'run',
            '--summary-json', tmp_path / 's.json'], domain_id, realtime_priority=priority)
        out, _ = driver.communicate(timeout=60)
    finally:
        stop(driver, first=signal.SIGINT)
    assert_run_ok(result, tmp_path / 's.json')
    assert driver.returncode == 0, out
    summary = load_json(tmp_path / 's.json')
    assert summary['plant'] == 'external'
    assert summary['stable'], summary
    assert max(summary['max_abs_error_rad']) < 0.05
    stats = load_json(tmp_path / 'driver.json')
    assert stats['commands_received'] > 0.5 * 5000     # most of the 5 s at 1 kHz answered
    assert wait_no_processes(str(tmp_path / 'run')) == []


def test_lockstep_graph_with_the_learning_network_reproduces_offline(graph_matches_offline):
    summary, _ = graph_matches_offline(['--mode', 'output_feedback', '--network', 'learning',
                                        *SHORT, '--seed', '3'])
    assert summary['network'] == 'learning'
    assert min(summary['weight_norm_final']) > 1.0      # the network learns in 1.5 s


def test_external_driver_is_answered_and_tracked_by_separate_processes(tmp_path):
    """bringup --plant external with every node in its own process (issue 8), against
    the independent 1 kHz driver: the loop must stay stable and the commands must answer
    the driver's samples (the stamp in their label is one the driver sent).  Not timed:
    on a loaded machine some samples go unanswered, so "most" is the criterion; a graph
    that answers nothing, answers with wrong stamps or loses the arm fails.  As in the
    wall-clock test, a stall of the shared VM can trip the watchdogs, so one second
    attempt is allowed and both are reported."""
    attempts = []
    for attempt in range(2):
        outcome = _run_against_minimal_driver(tmp_path / f'try{attempt}', new_domain_id())
        attempts.append(outcome)
        if outcome['ok']:
            break
    print(f'separate processes vs minimal driver: {attempts}')
    assert attempts[-1]['ok'], attempts


def _run_against_minimal_driver(tmp_path, domain_id: int) -> dict:
    import subprocess

    from graphutil import PYTHON, graph_env
    tmp_path.mkdir()
    # A real driver runs its 1 kHz loop at real-time priority; so does ours here, else
    # our SCHED_FIFO nodes (the subject: holding 1 kHz across processes) starve it.
    driver = subprocess.Popen([PYTHON, str(ROOT / 'examples' / 'minimal_driver.py'),
                               '--duration', '30', '--stats', str(tmp_path / 'driver.json'),
                               '--rt-priority', '80'],
                              env=graph_env(domain_id), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        result = run_script('bringup.py', [
            '--plant', 'external', '--clock', 'wall', '--duration', '5', '--settle', '3',
            '--realtime', 'on', '--quiet', '--domain-id', str(domain_id),
            '--run-dir', str(tmp_path / 'run'), '--summary-json', str(tmp_path / 's.json')],
            domain_id)
        out, _ = driver.communicate(timeout=60)
    finally:
        stop(driver, first=signal.SIGINT)
    # exit 3 = a safety event (docs/guides/safety.md), e.g. the watchdog after a stall of the
    # shared VM: a failed attempt (the docstring's second attempt), not a crash
    assert result.returncode in (0, 3), result.stdout + result.stderr
    assert driver.returncode == 0, out
    assert wait_no_processes(str(tmp_path / 'run')) == []
    summary = load_json(tmp_path / 's.json')
    stats = load_json(tmp_path / 'driver.json')
    assert summary['plant'] == 'external'
    window = stats['samples_in_answered_window']
    answered = stats['samples_answered'] / window if window else 0.0
    # Tracking: the error stays small after settling.  Not summary['stable'], which
    # also fails a run whose torque saturated once after a stall of the shared VM
    # (the watchdogs zero the torque, the catch-up saturates); that is reported.
    errors = summary['max_abs_error_rad']
    ok = (result.returncode == 0
          and all(math.isfinite(e) and e < 0.05 for e in errors)
          and window >= 4000                       # ~5 s of control at 1 kHz
          and answered > 0.5                       # most samples answered
          # the arm did not fall while controlled (after the session it falls freely)
          and max(stats['max_abs_position_controlled_rad']) < 1.0)
    return {'ok': bool(ok), 'exit': result.returncode, 'stable': summary['stable'],
            'saturated_ticks': summary['saturated_ticks'], 'answered': round(answered, 3),
            'window': window, 'max_error_rad': summary['max_abs_error_rad'],
            # what made a run exit 3, for the report
            'safety_events': [(e['side'], e['kind'], e['t_s'], e['reason'])
                              for e in summary['safety']['events'][:4]]}
