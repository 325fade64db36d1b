"""Tier 3: the controlled stop on the real graph, and the safety report of the run.

bringup (lockstep, composed, output feedback, 14 s); the test publishes the e-stop on
/rehab/estop once /clock passes 7 s.  Checked from the plant's log (the true arm):
it comes to rest within safety.stop.stop_time_s (plus the time the e-stop takes to
arrive), stays inside its limits, and the summary's ``safety`` object reports the
e-stop, and /diagnostics goes ERROR on both sides naming it.  A subscriber of
/rehab/safety_state created only after the e-stop engaged (a late console) gets
both sides' ERROR naming it at once: the topic is latched.  An e-stop is a
commanded stop: bringup exits 0.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool

from graphutil import RosTester, run_script, start_script, wait_no_processes
from graphutil import stop as stop_bringup
from rehab_analysis.graph_log import load_tick_log
from rehab_config.schema import load_config
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph


def test_estop_at_7_s_on_the_graph_brings_the_arm_to_rest_and_is_reported(tmp_path, domain_id):
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    bag = tmp_path / 'bag'
    # 14 s: the late subscriber must join while the nodes (and their latched state) live
    proc = start_script('bringup.py', ['--duration', '14', '--settle', '1', '--composed',
                                       '--quiet', '--domain-id', domain_id, '--run-dir', run_dir,
                                       '--summary-json', summary_path, '--record', bag],
                        domain_id)
    t = RosTester(domain_id)
    try:
        # the newest /clock only (best effort, depth 1, as rclpy's TimeSource): a deep
        # reliable queue makes a starved tester read time seconds behind the run's
        clock = t.collect(Clock, topics.CLOCK, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        diagnostics = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 50)
        estop = t.publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
        now = lambda: topics.stamp_to_ns(clock[-1].clock) * 1e-9 if clock else 0.0  # noqa
        assert t.spin_until(lambda: now() >= 7.0, 120.0), 'the run never reached 7 s'
        estop.publish(Bool(data=True))
        engaged_at = now()
        # a console that subscribes only after the e-stop engaged (late) still sees it,
        # from both sides: /rehab/safety_state is latched.  "After": once /diagnostics
        # showed it (or 5 s, if a loaded machine lost those), in wall time: this
        # process's view of /clock lags behind the run's when it is starved
        t.spin_until(lambda: len(errors_of(diagnostics)) == 2, 5.0)
        late = t.collect(DiagnosticArray, topics.SAFETY_STATE, topics.QOS_LATCHED)

        def late_sees_estop() -> bool:
            return all('emergency stop' in latest_states(late).get(f'rehab/{side}', ('', ''))[1]
                       for side in ('plant', 'controller'))
        late_ok = t.spin_until(late_sees_estop, 30.0)
        t.spin_until(lambda: proc.poll() is not None, 120.0)
        out, err = proc.communicate(timeout=60)
    finally:
        t.close()
        if proc.poll() is None:          # the test failed early: SIGTERM, then the group
            stop_bringup(proc, str(run_dir))
    assert wait_no_processes(str(run_dir)) == []
    assert proc.returncode == 0, out + err
    states = latest_states(late)
    print(f'late subscriber of {topics.SAFETY_STATE}: {states}')
    assert late_ok, states
    assert all(states[f'rehab/{side}'][0] == DiagnosticStatus.ERROR
               for side in ('plant', 'controller')), states
    errors = errors_of(diagnostics)
    assert 'emergency stop' in errors.get('rehab/plant', ''), errors
    assert 'emergency stop' in errors.get('rehab/controller', ''), errors
    assert 'safety.estops' in out and 'estop only' in out
    summary = json.loads(summary_path.read_text())
    safety = summary['safety']
    assert safety['estops'] == 1 and safety['verdict'] == 'estop only', safety
    assert safety['safe_stops'] == []
    cfg = load_config()
    stop = cfg.safety.stop
    plant = json.loads((run_dir / 'plant.json').read_text())
    started = plant['stop']['started_s']
    print(f'e-stop published at sim {engaged_at:.3f} s, plant stop from {started:.3f} s, '
          f'at rest {plant["stop"]["rest_reached_s"]} s; events {safety["events"]}')
    # the e-stop takes effect once delivered (sim time runs on meanwhile; loaded machine)
    assert 7.0 <= started <= engaged_at + 2.0
    assert plant['stop']['overruns'] == 0
    assert plant['stop']['rest_reached_s'] - started <= stop.stop_time_s
    log = load_tick_log(run_dir, 'plant')
    t_s, q, v = log['t_s'], log['position_rad'], log['velocity_radps']
    after = t_s >= started
    assert np.all(np.abs(q[after]) <= cfg.safety.position_limit_rad)
    assert np.all(np.abs(v[after]) <= cfg.safety.velocity_limit_radps)
    held = t_s >= plant['stop']['rest_reached_s']
    assert np.max(np.abs(q[held] - q[held][0])) < 0.15      # held where it stopped
    # the bag alone shows the e-stop on the figures' timeline
    out = tmp_path / 'analysis'
    result = run_script('analyze.py', [bag, '--out', out])
    assert result.returncode == 0, result.stdout + result.stderr
    analysed = json.loads((out / 'summary.json').read_text())
    assert [e['kind'] for e in analysed['safety']['events']] == ['estop']
    assert (out / 'safety_timeline.png').stat().st_size > 10_000


def errors_of(msgs: list) -> dict[str, str]:
    """status name -> message of the rehab nodes' ERRORs seen on /diagnostics."""
    return {s.name: s.message for m in msgs for s in m.status
            if s.level == DiagnosticStatus.ERROR and 'emergency stop' in s.message}


def latest_states(msgs: list) -> dict[str, tuple[bytes, str]]:
    """status name -> (level, message) of the newest /rehab/safety_state of each node."""
    states = {}
    for msg in msgs:
        for status in msg.status:
            states[status.name] = (status.level, status.message)
    return states
