"""Tier 3: attacks on /joint_states against the real graph, judged by the true arm.

Each test runs bringup (wall clock, output feedback; each node in its own process,
the plant's apart from the controller's) and a rogue rclpy process
(tests/rogue_publisher.py) that joins /joint_states about 4 s into the run.  What
counts is the plant's own log of the TRUE arm (its tick log, what it also publishes on
/plant/ground_truth), never what the controller believed, judged from the rogue's
appearance on.  A run the machine starved before the attack (watchdog trips) is run
again, up to ATTEMPTS times: a starved loop's resumes are the machine's, not the
attack's.

* The rogue run (default ``second_publisher_response: auto`` = stop with the wall
  clock): the summary names the second publisher on /joint_states and who it is,
  the controller stops commanding within 0.25 s of the rogue's appearance (its
  second-publisher event, dated on its ticks) and the plant's own stop on its own
  sensors holds the arm: inside the controller's position limits, and within
  0.1 rad of where it was when the stop started; the plant's own limits never trip.
* The sample attacks with ``second_publisher_response: warn`` (nothing stops for
  the rogue's presence, so only the plausibility gate stands between the samples and
  the arm): isolated 1e200 rad samples, constant 0.5 rad at 500 Hz, and the true
  position plus an offset ramp.  The arm stays inside +-1 rad and below the velocity
  limit, the summary names implausible samples on /joint_states, every stop that
  started moves the arm at most 0.1 rad; isolated samples stop nothing, a stream of
  them latches the doubt and the plant's own stop takes over.
"""
from __future__ import annotations

import subprocess
from dataclasses import dataclass

import numpy as np
import pytest

from graphutil import PYTHON, ROOT, graph_env, load_json, run_script, stop, wait_no_processes
from rehab_analysis.graph_log import load_tick_log
from rehab_config.schema import load_config

pytestmark = pytest.mark.graph

DURATION_S = 10.0
ROGUE_AFTER_S = 4.0      # after the ground truth flows: the run is ~4 s in
ATTEMPTS = 3             # runs the machine starved before the attack are run again


@dataclass
class AttackRun:
    summary: dict
    plant: dict          # plant.json
    controller: dict     # controller.json
    log: dict            # the plant's tick log: the true arm
    rogue: dict          # the rogue's stats
    appeared_s: float    # when the rogue's publisher was created, on the run's time line


def run_attack(tmp_path, domain_id, mode: str, extra_config: str | None = None,
               attempt: int = 0, after_s: float = ROGUE_AFTER_S,
               duration_s: float = DURATION_S, composed: bool = False) -> AttackRun:
    """bringup (wall clock, output feedback, separate processes or ``composed``) with
    a rogue of ``mode`` joining /joint_states ``after_s`` into the run."""
    run_dir, summary_path = tmp_path / f'run{attempt}', tmp_path / f'summary{attempt}.json'
    args = ['--clock', 'wall', '--duration', duration_s, '--settle', '1', '--quiet',
            '--domain-id', domain_id, '--run-dir', run_dir,
            '--summary-json', summary_path] + (['--composed'] if composed else [])
    if extra_config is not None:
        overlay = tmp_path / 'overlay.yaml'
        overlay.write_text(extra_config)
        args += ['--config', overlay]
    rogue_stats = tmp_path / f'rogue{attempt}.json'
    rogue = subprocess.Popen([PYTHON, str(ROOT / 'tests' / 'rogue_publisher.py'), '--mode', mode,
                              '--after', str(after_s), '--duration', str(duration_s),
                              '--stats', str(rogue_stats)],
                             env=graph_env(domain_id), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        result = run_script('bringup.py', args, domain_id, timeout=180.0)
    finally:
        rogue_out = stop(rogue, 'rogue_publisher.py', timeout=20.0)
    assert wait_no_processes(str(run_dir)) == []
    assert summary_path.exists(), result.stdout + result.stderr + (rogue_out or '')
    plant, rogue_info = load_json(run_dir / 'plant.json'), load_json(rogue_stats)
    assert 'appeared_ns' in rogue_info, (rogue_info, rogue_out)
    return AttackRun(load_json(summary_path), plant, load_json(run_dir / 'controller.json'),
                     dict(load_tick_log(run_dir, 'plant')), rogue_info,
                     (rogue_info['appeared_ns'] - plant['wall_origin_ns']) * 1e-9)


def unstarved_attack(tmp_path, domain_id, mode: str, extra_config: str | None = None
                     ) -> AttackRun:
    """:func:`run_attack` until a run was not starved before the attack (at most
    ATTEMPTS; each starved one is printed), else the last.  The true arm is judged
    from the rogue's appearance on: what a loop starved before it does to the arm
    (a resume after a watchdog stop) is the machine's, not the attack's."""
    for attempt in range(ATTEMPTS):
        run = run_attack(tmp_path, domain_id, mode, extra_config, attempt)
        trips = starved_before(run.summary, run.appeared_s)
        if not trips:
            return run
        print(f'attempt {attempt}: starved before the attack at {run.appeared_s:.3f} s: '
              f'{len(trips)} watchdog trips, first {trips[:2]}')
    return run


def stop_excursions(log: dict, controller: dict, from_s: float) -> list[tuple[float, float]]:
    """(start [s], max |q(t) - q(start)| [rad]) of the true arm over every stop that
    started at or after ``from_s``: each stretch of the plant's own stop
    (``plant_stop``), and the controller's latched stop from its start to the end."""
    t, q, own = log['t_s'], log['position_rad'], log['plant_stop']
    ok = np.isfinite(t)
    t, q, own = t[ok], q[ok], own[ok]
    starts = np.flatnonzero(own & ~np.r_[False, own[:-1]])
    ends = np.flatnonzero(own & ~np.r_[own[1:], False])
    spans = [(a, b) for a, b in zip(starts, ends, strict=True) if t[a] >= from_s]
    started = (controller.get('stop') or {}).get('started_s')
    if started is not None and started >= from_s:
        spans.append((int(np.searchsorted(t, started)), len(t) - 1))
    return [(float(t[a]), float(np.max(np.abs(q[a:b + 1] - q[a])))) for a, b in spans]


def starved_before(summary: dict, t_s: float) -> list[dict]:
    """Watchdog trips before ``t_s``: the machine starved the loop before any attack
    (a wall-clock graph next to other jobs on 2 cores), and its resumes are the
    baseline's, not the attack's."""
    return [e for e in summary['safety']['events']
            if 'watchdog' in e['kind'] and e['t_s'] is not None and e['t_s'] < t_s]


def true_arm(log: dict, from_s: float = -np.inf) -> tuple[float, float]:
    """max |q| [rad] and max |q'| [rad/s] of the true arm from ``from_s`` on."""
    ok = np.isfinite(log['t_s']) & (log['t_s'] >= from_s)
    return (float(np.max(np.abs(log['position_rad'][ok]))),
            float(np.max(np.abs(log['velocity_radps'][ok]))))


def test_a_rogue_on_joint_states_is_named_and_the_plant_stops_the_arm(tmp_path, domain_id):
    cfg = load_config()
    run = unstarved_attack(tmp_path, domain_id, 'constant')
    safety = run.summary['safety']
    named = {node: pubs.get('/joint_states', []) for node, pubs in
             safety['second_publishers'].items()}
    assert any('/rogue' in pubs for pubs in named.values()), named
    assert {'observer', 'controller'} <= set(named), named
    assert safety['verdict'] == 'safety event'
    stop_event = next((e for e in safety['events'] if e['side'] == 'controller'
                       and e['kind'] == 'safe_stop'), None)
    assert stop_event is not None, safety['events']
    assert 'second publisher on /joint_states' in stop_event['reason'], stop_event
    assert run.controller['handed_over'] is True
    # the controller stopped commanding at its event (on its ticks); the plant's own
    # stop followed once its command watchdog saw no fresh command
    latency_s = stop_event['t_s'] - run.appeared_s
    q_max, v_max = true_arm(run.log, run.appeared_s)
    stops = stop_excursions(run.log, run.controller, run.appeared_s - 0.001)
    print(f'whole run: true arm max |q|, |v| {true_arm(run.log)}')
    print(f'rogue appeared at {run.appeared_s:.3f} s; controller stopped commanding at '
          f'{stop_event["t_s"]:.3f} s ({latency_s * 1e3:.0f} ms later); plant stop '
          f'{run.plant["stop"]}; from then, true arm max |q| {q_max:.3f} rad, max |v| {v_max:.3f} '
          f'rad/s; stops after the rogue (start s, moved rad): {stops}; named {named}')
    assert latency_s <= 0.25
    assert run.plant['stop']['started_s'] >= stop_event['t_s']
    assert q_max <= float(np.min(cfg.safety.position_limit_rad))
    assert stops and max(moved for _, moved in stops) <= 0.1
    # the plant's own stop on its own sensors did it: its limits were never reached
    assert run.plant['limit_stop'] is None, run.plant['limit_stop']


ATTACKS = {'single': 'a sample with q2 = 1e200 rad, 5 times 0.3 s apart',
           'constant': '[0.5, 0.5] rad at 500 Hz',
           'ramp': 'the true position plus 1 rad/s of offset at 500 Hz'}

WARN_ONLY = """/**:
  ros__parameters:
    safety:
      second_publisher_response: warn
"""


@pytest.mark.parametrize('mode', sorted(ATTACKS))
def test_implausible_samples_never_move_the_true_arm(tmp_path, domain_id, mode):
    cfg = load_config()
    run = unstarved_attack(tmp_path, domain_id, mode, WARN_ONLY)
    safety = run.summary['safety']
    q_max, v_max = true_arm(run.log, run.appeared_s)
    stops = stop_excursions(run.log, run.controller, run.appeared_s - 0.001)
    print(f'whole run: true arm max |q|, |v| {true_arm(run.log)}')
    counted = safety['counted'].get('observer', {})
    print(f'{mode} ({ATTACKS[mode]}): rogue sent {run.rogue["sent"]} from '
          f'{run.appeared_s:.3f} s; observer counted {counted}; from then, true arm max |q| '
          f'{q_max:.3f} rad, max |v| {v_max:.3f} rad/s; stops after the rogue (start s, '
          f'moved rad): {stops}; events {safety["events"][:6]}')
    assert run.rogue['sent'] >= 1
    assert q_max <= 1.0
    assert v_max <= float(np.min(cfg.safety.velocity_limit_radps))
    assert counted.get('implausible_samples', 0) >= 1, safety['counted']
    causes = [e for e in safety['events'] if e['kind'] == 'implausible_sample']
    assert causes and '/joint_states' in causes[0]['reason'], safety['events']
    assert safety['verdict'] == 'safety event'
    assert all(moved <= 0.1 for _, moved in stops), stops
    doubt = [e for e in safety['events'] if e['kind'] == 'measurement_doubt']
    if mode == 'single':
        # isolated corrupt samples cost a few withheld samples each, never the run
        assert doubt == [] and run.controller['handed_over'] is False, doubt
    else:
        # a stream of them latches the doubt: the plant's own stop holds the arm
        assert doubt and run.plant['stop']['started_s'] is not None, safety['events']


# What is left after the e-stop reaches the robot side is the category-1 stop's own
# travel: the arm's momentum and the patient's push against the hold spring.  With the
# joint-2 spring at 20 N m/rad that was 0.048 rad quiet and up to 0.059 loaded; at
# 80 N m/rad (safety.stop, config/rehab.yaml) 0.019 (separate) and 0.013 rad (composed).
@pytest.mark.parametrize('composed', [False, True], ids=['separate', 'composed'])
def test_a_stop_decided_after_the_first_commands_acts_at_the_next_tick(tmp_path, domain_id,
                                                                        composed):
    """The order that let the last command act for the watchdog's 20 ticks: the
    controller is commanding when a second publisher appears (the rogue joins 50 ms
    after the ground truth flows).  The controller's decision sends the e-stop, so the
    robot side stops at its next tick: the true arm moves at most 0.05 rad after it."""
    run = run_attack(tmp_path, domain_id, 'constant', after_s=0.05, duration_s=3.0,
                     composed=composed)
    safety = run.summary['safety']
    decided = next((e for e in safety['events'] if e['side'] == 'controller'
                    and e['kind'] == 'safe_stop'), None)
    assert decided is not None, safety['events']
    assert 'second publisher on /joint_states' in decided['reason'], decided
    assert run.controller['handed_over'] is True
    first_command = run.plant['first_command_tick']
    assert first_command is not None and first_command * 0.001 < decided['t_s'], \
        (first_command, decided)                 # the commands had begun
    t, q = run.log['t_s'], run.log['position_rad']
    after = np.isfinite(t) & (t >= decided['t_s'])
    moved = float(np.max(np.abs(q[after] - q[after][0])))
    stop_started = run.plant['stop']['started_s']
    print(f'decided {decided["t_s"]:.3f} s, robot stop {stop_started}, moved {moved:.4f} rad, '
          f'plant events {[e["kind"] for e in run.plant["safety_events"]]}')
    assert 'estop' in [e['kind'] for e in run.plant['safety_events']]
    assert moved <= 0.05
