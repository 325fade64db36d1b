"""Tier 3: a 300 ms stall of the controller (SIGSTOP, then SIGCONT) mid-run.

Issue 10: "After a short stall (for example SIGSTOP of the controller for 300 ms) the
controlled stop holds the arm within limits, and the run can resume."  bringup runs
the wall-clock graph as separate processes; the test freezes the controller process
for 300 ms once control runs.  What the design promises, checked from the plant's
log (the true arm) and the run's summary:

* the plant's command watchdog fires and its own controlled stop holds the arm: it
  does not fall, stays inside the controller's limits, and comes to rest;
* the controller's commands queued for samples from before the stop are ignored
  (they answer old samples), so no stale torque is applied;
* control resumes by itself (docs/guides/safety.md, "Re-entry after a watchdog
  stop"): no stop is latched, the plant's stop ends, and the run tracks again until
  its planned end;
* the run reports it: the summary's ``safety`` names the plant's command watchdog,
  and bringup exits 3 (a safety event not commanded by an e-stop).

The 300 ms is the stimulus (a fixed SIGSTOP window); everything after it waits for
conditions.  No timing is asserted.
"""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray

from graphutil import (
    RosTester,
    diagnostics_of,
    processes_mentioning,
    start_script,
    stop,
    wait_for_text,
    wait_no_processes,
)
from rehab_analysis.graph_log import load_tick_log
from rehab_config.schema import load_config
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph
STALL_S = 0.3


def _freeze_the_controller(t: RosTester, run_dir, stalls_s, gap_s: float,
                           probe=lambda: None) -> list:
    """SIGSTOP the run's controller process for each of ``stalls_s`` [s], ``gap_s``
    apart (the ROS tester spins meanwhile); returns ``probe()`` taken after each stall."""
    [pid] = [p for p, cmd in processes_mentioning(str(run_dir))
             if '-m rehab_controller.node ' in cmd]
    seen = []
    for i, stall_s in enumerate(stalls_s):
        if i:
            t.spin_for(gap_s)
        os.kill(pid, signal.SIGSTOP)
        try:
            t.spin_for(stall_s)
        finally:
            os.kill(pid, signal.SIGCONT)
        seen.append(probe())
    return seen


def _run_with_a_stall(tmp_path, domain_id, stalls=(STALL_S,), gap_s: float = 0.0) -> tuple:
    """One wall-clock run, the controller frozen for each of ``stalls`` [s] (``gap_s``
    apart) once 3 s have run; returns (bringup, its output, the plant tick after the
    first stall)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    proc = start_script('bringup.py', ['--clock', 'wall', '--duration', '8', '--settle', '1',
                                       '--quiet', '--realtime', 'off', '--domain-id', domain_id,
                                       '--run-dir', run_dir, '--summary-json', summary_path],
                        domain_id)
    t = RosTester(domain_id)
    try:
        diagnostics = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        wait_for_text(run_dir / 'plant.log', 'time starts', 120.0)
        tick = lambda: int(diagnostics_of(diagnostics, 'plant').get('tick', 0))  # noqa: E731
        assert t.spin_until(lambda: tick() >= 3000, 60.0), 'the run did not reach 3 s'
        stalled_at = _freeze_the_controller(t, run_dir, stalls, gap_s, probe=tick)[0]
        assert t.spin_until(lambda: proc.poll() is not None, 120.0), 'bringup did not end'
        out, err = proc.communicate(timeout=60)
    finally:
        t.close()
        stop(proc, str(run_dir))
    assert wait_no_processes(str(run_dir)) == []
    return proc, out + err, stalled_at


def test_a_300_ms_stall_of_the_controller_is_held_by_the_plant_and_control_resumes(
        tmp_path, domain_id):
    # What is tested needs a loop that kept time up to the stall.  On a starved machine
    # (CI at load 4-5) a wall-clock run can end in a safety stop before it (a joint-1
    # velocity limit at 2.19 s): that attempt is reported and run again, up to 3 times.
    for attempt in range(3):
        where = tmp_path / f'attempt{attempt}'
        proc, output, stalled_at = _run_with_a_stall(where, domain_id)
        run_dir, summary_path = where / 'run', where / 'summary.json'
        stops = json.loads(summary_path.read_text())['safety']['safe_stops']
        early = [e for e in stops if e['t_s'] < stalled_at * 1e-3 - STALL_S]
        if not early:
            break
        print(f'attempt {attempt}: starved into a stop before the stall: {early}')
    cfg = load_config()
    summary = json.loads(summary_path.read_text())
    safety = summary['safety']
    plant = json.loads((run_dir / 'plant.json').read_text())
    ctrl = json.loads((run_dir / 'controller.json').read_text())
    log = load_tick_log(run_dir, 'plant')
    n = plant['ticks_completed']
    t_s, q, v = log['t_s'][:n], log['position_rad'][:n], log['velocity_radps'][:n]
    stopped = log['plant_stop'][:n]
    print(f'stall near plant tick {stalled_at}; plant stops: '
          f'{[e for e in safety["events"] if e["side"] == "plant"]}; late commands '
          f'{plant["late_commands"]}; controller safe stop {ctrl["safe_stop"]}; '
          f'exit {proc.returncode}')
    # the run went on to its planned end, and said what happened
    assert plant['completed'], plant
    assert proc.returncode == 3, output
    assert safety['verdict'] == 'safety event' and safety['safe_stops'] == [], safety
    assert safety['watchdog_trips']['plant_command'] >= 1
    # the stall's stop: the longest run of the plant's own stop after start-up
    first_driven = int(np.flatnonzero(~stopped)[0])
    edges = np.flatnonzero(np.diff(stopped[first_driven:].astype(np.int8))) + first_driven + 1
    runs = list(zip(edges[::2], edges[1::2], strict=False))
    start, end = max(runs, key=lambda r: r[1] - r[0])
    print(f'the plant held the arm over ticks {start}..{end} ({end - start} ticks)')
    assert end - start >= 0.2 * cfg.rate_hz        # most of the 300 ms, in plant ticks
    assert [e for e in safety['events'] if e['side'] == 'plant'
            and e['kind'] == 'command_watchdog' and e['t_s'] == pytest.approx(t_s[start])]
    # held, not fallen: inside the controller's limits, near where the stop began
    assert np.all(np.abs(q[start:end]) <= cfg.safety.position_limit_rad)
    assert np.all(np.abs(v[start:end]) <= cfg.safety.velocity_limit_radps)
    assert np.max(np.abs(q[start:end] - q[start])) < 0.1, 'the arm fell'
    # control resumed: no stop latched on either side, driven again to the end
    assert ctrl['safe_stop'] is None and plant['limit_stop'] is None
    assert np.count_nonzero(~stopped[end:]) >= 0.5 * (n - end)   # a loaded VM trips too
    assert np.all(np.abs(q[end:]) <= cfg.safety.position_limit_rad)


def _driver_reports(states: list, since_ns: int, zero: bool) -> bool:
    """The driver's newest /joint_states, sampled after ``since_ns``, reports 0 N m on
    both joints (``zero``: its watchdog stop; a law holding the arm up never commands
    exactly 0 on both) or a torque (not ``zero``: the law drives)."""
    if not states:
        return False
    msg = states[-1]
    stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return stamp_ns >= since_ns and (list(msg.effort) == [0.0, 0.0]) == zero


def _freeze_until_the_driver_stops(t: RosTester, pid: int, states: list, fall_s: float,
                                   timeout_s: float = 10.0) -> None:
    """SIGSTOP the controller until the driver reports its watchdog's 0 N m on
    /joint_states, and ``fall_s`` longer (the arm falls, the reference moves on); then
    SIGCONT and wait until the driver reports a torque again (the law took the arm
    back).  Each stall is so a watchdog stop, whatever the scheduler did."""
    frozen_ns = time.time_ns()       # the driver stamps its samples with system time
    os.kill(pid, signal.SIGSTOP)
    try:
        tripped = t.spin_until(lambda: _driver_reports(states, frozen_ns, True), timeout_s)
        if tripped:
            t.spin_for(fall_s)
    finally:
        resumed_ns = time.time_ns()
        os.kill(pid, signal.SIGCONT)
    assert tripped, f'the driver reported no watchdog stop within {timeout_s:g} s of the freeze'
    assert t.spin_until(lambda: _driver_reports(states, resumed_ns, False), timeout_s), \
        'the driver reported no torque again after the controller resumed'


def _stall_against_the_minimal_driver(tmp_path, domain_id, fall_s: float, count: int,
                                      gap_s: float) -> tuple:
    """bringup --plant external (separate processes) against examples/minimal_driver.py,
    whose watchdog stop is 0 N m (the arm falls while it lasts); once the controller
    has run 2 s, ``count`` stalls ``gap_s`` apart, each one frozen until the driver
    reports its watchdog stop, plus ``fall_s`` (_freeze_until_the_driver_stops).  The
    driver publishes the torque it applies (``--names``: efforts filled).  Both sides
    at real-time priority, as test_graph's external-driver runs (the subject is the
    stall, not a loop the machine starves throughout).  Returns (bringup's exit, the
    controller's log, the driver's trajectory)."""
    import subprocess

    from sensor_msgs.msg import JointState

    from graphutil import PYTHON, ROOT, graph_env
    tmp_path.mkdir(parents=True, exist_ok=True)
    run_dir, arm = tmp_path / 'run', tmp_path / 'arm.npz'
    driver = subprocess.Popen([PYTHON, str(ROOT / 'examples' / 'minimal_driver.py'),
                               '--duration', '30', '--stats', str(tmp_path / 'driver.json'),
                               '--trajectory', str(arm), '--rt-priority', '80',
                               '--names', 'joint1,joint2'],
                              env=graph_env(domain_id), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    proc = start_script('bringup.py', ['--plant', 'external', '--clock', 'wall',
                                       '--duration', '7', '--settle', '1', '--quiet',
                                       '--realtime', 'on', '--domain-id', domain_id,
                                       '--run-dir', run_dir,
                                       '--summary-json', tmp_path / 's.json'], domain_id)
    t = RosTester(domain_id)
    try:
        # keep-last 1, best effort: always the driver's newest sample, however slow
        # this process reads
        states = t.collect(JointState, topics.JOINT_STATES, topics.QOS_STATE_READER_REALTIME)
        wait_for_text(run_dir / 'controller.log', 'connected', 120.0)   # activated
        t.spin_for(2.0)
        [pid] = [p for p, cmd in processes_mentioning(str(run_dir))
                 if '-m rehab_controller.node ' in cmd]
        for i in range(count):
            if i:
                t.spin_for(gap_s)
            _freeze_until_the_driver_stops(t, pid, states, fall_s)
        assert t.spin_until(lambda: proc.poll() is not None, 120.0), 'bringup did not end'
        proc.communicate(timeout=60)
        driver.communicate(timeout=60)
    finally:
        t.close()
        stop(proc, str(run_dir))
        stop(driver, first=signal.SIGINT)
    assert wait_no_processes(str(run_dir)) == []
    return (proc.returncode, json.loads((run_dir / 'controller.json').read_text()),
            dict(np.load(arm)))


def test_after_a_stall_the_law_takes_a_falling_arm_back_without_a_jolt(tmp_path, domain_id):
    """The driver contract's watchdog stop may be 0 N m (examples/minimal_driver.py):
    during each stall of the controller, held until the driver reports that stop and
    60 ms longer, the arm falls under gravity, and the reference moves on.  Resumed as
    it was, the law met the fallen, moving arm with a saturated command (+-50 N m;
    25 rad/s on a starved machine).  Through its re-entry (rehab_controller.reentry)
    it takes the arm back from a hold: judged on the driver's own log, the torque over
    the 100 ticks after each hand-back stays below the limit (no saturation), and the
    arm below the controller's velocity limit."""
    cfg = load_config()
    # A start the machine starved (the driver's 0 N m stop lets the arm fall before the
    # first stall: a latched limit stop at 0.64 s was seen) tests nothing here: run
    # again, up to 3 times, each reported.
    for attempt in range(3):
        code, ctrl, arm = _stall_against_the_minimal_driver(
            tmp_path / f'attempt{attempt}', domain_id, 0.06, 3, 0.7)
        early = [e for e in ctrl['safety_events'] if e['t_s'] is not None and e['t_s'] < 1.5]
        if not early:
            break
        print(f'attempt {attempt}: starved before the stalls: {early}')
    stopped, tau, v = arm['watchdog'], arm['torque_nm'], arm['velocity_radps']
    handbacks = _driven_again(stopped)
    after = [float(np.max(np.abs(tau[k:k + 100]))) for k in handbacks]
    driven = np.flatnonzero(~stopped)      # after the session the arm falls freely
    v_max = float(np.max(np.abs(v[driven[0] + 1000:driven[-1]])))
    print(f'hand-backs at driver ticks {handbacks}; max |tau| over the 100 ticks after '
          f'each {[round(x, 2) for x in after]} N m; arm max |v| after 1 s {v_max:.3f} '
          f'rad/s while driven; controller {ctrl.get("reentries")} re-entries, '
          f'{ctrl.get("late_steps_held")} late steps held; exit {code}')
    assert len(handbacks) >= 3, handbacks             # each stall stopped the driver
    assert ctrl['reentries'] >= 3, ctrl
    # the hold brakes with at most its own max_brake_torque_nm plus gravity (27.6 N m
    # on joint 1); the saturated law (50 N m) must never meet the arm
    assert max(after) < 0.9 * float(np.min(cfg.safety.torque_limit_nm)), after
    assert v_max < float(np.min(cfg.safety.velocity_limit_radps))
    assert ctrl['safe_stop'] is None, ctrl['safe_stop']


def _driven_again(stopped: np.ndarray) -> list[int]:
    """Ticks at which the plant's own stop ended after start-up (the law drives again)."""
    first_driven = int(np.flatnonzero(~stopped)[0])
    ends = np.flatnonzero(stopped[:-1] & ~stopped[1:]) + 1
    return [int(k) for k in ends if k > first_driven]


def test_after_repeated_stalls_the_law_takes_the_arm_back_without_a_jolt(tmp_path, domain_id):
    """Starved loop: the controller frozen 5 times for 60 ms (each past both watchdogs'
    20 ms), 0.6 s apart.  After each the plant's stop held the arm while the reference
    moved on; the law must take it back through its re-entry (rehab_controller.reentry),
    not with the saturated command it computed before (+-50 N m, 25 rad/s on a starved
    machine).  Judged on the plant's log: the torque applied over the 50 ticks after
    each hand-back and the true arm's velocity."""
    cfg = load_config()
    proc, output, _ = _run_with_a_stall(tmp_path, domain_id, stalls=(0.06,) * 5, gap_s=0.6)
    run_dir = tmp_path / 'run'
    plant = json.loads((run_dir / 'plant.json').read_text())
    ctrl = json.loads((run_dir / 'controller.json').read_text())
    log = load_tick_log(run_dir, 'plant')
    n = plant['ticks_completed']
    v, tau = log['velocity_radps'][:n], log['applied_torque_nm'][:n]
    stopped = log['plant_stop'][:n]
    handbacks = _driven_again(stopped)
    first_driven = int(np.flatnonzero(~stopped)[0])
    after = [float(np.max(np.abs(tau[k:k + 50]))) for k in handbacks]
    v_max = float(np.max(np.abs(v[first_driven + 1000:])))   # after the initial transient
    print(f'hand-backs at ticks {handbacks}; max |tau| over the 50 ticks after each '
          f'{[round(x, 2) for x in after]} N m; true arm max |v| after 1 s {v_max:.3f} '
          f'rad/s; controller re-entries {ctrl["reentries"]} (late steps held '
          f'{ctrl["late_steps_held"]}, largest offset {ctrl["reentry_max_offset_rad"]:.4f} rad); '
          f'plant watchdog trips {plant["command_watchdog_trips"]}; exit {proc.returncode}')
    assert plant['completed'], plant
    assert plant['command_watchdog_trips'] >= 1 and handbacks, plant   # the stalls bit
    assert ctrl['reentries'] >= 1, ctrl
    limit = float(np.min(cfg.safety.torque_limit_nm))
    assert max(after) <= 0.5 * limit, after
    assert v_max < float(np.min(cfg.safety.velocity_limit_radps))
    assert ctrl['safe_stop'] is None and plant['limit_stop'] is None
