"""The MuJoCo driver: the driver contract's duties (tier 1), and the graph (tier 3).

Tier 1 (rehab_mujoco.driver_run, no ROS): its own clamp, the lockstep's stamp matching,
the command watchdog and its release, the e-stop, the own limits (latched), and the
hold before the first caught-up command, each on the MuJoCo arm.

Tier 3: ``bringup.py --plant mujoco --mode output_feedback`` runs the real graph
against the driver node: in lockstep it gives offline ``simulate.py --plant mujoco``'s
summary (deterministic); on the wall clock it runs with no safety event.
"""
from __future__ import annotations

import numpy as np
import pytest

from graphutil import (
    assert_run_ok,
    load_json,
    run_script,
    wait_no_processes,
)
from rehab_config.schema import load_config
from rehab_mujoco.driver_run import MujocoDriverRun

DT_NS = 1_000_000


def driver(clock='sim', duration_s=2.0, plant=None, shared=None):
    tree = {'/**': {'run': {'duration_s': duration_s, 'settle_s': 0.5}, **(shared or {})}}
    if plant:
        tree['plant'] = plant
    return MujocoDriverRun(load_config(overrides=tree), clock)


def gravity_hold(run):
    """A command that holds the arm where it is (its own G(q)), for a few ticks."""
    return run.guard.stop._gravity(run.plant.position_rad)


def test_lockstep_applies_only_the_answer_to_the_awaited_sample_and_clamps():
    run = driver()
    stamp, *_ = run.next_sample()
    assert not run.take_command(np.array([1.0, 1.0]), stamp + DT_NS, 0)   # another stamp
    assert run.stale_commands == 1 and run.tick == 0
    assert run.take_command(np.array([80.0, -70.0]), stamp, 0)            # the answer
    assert run.tick == 1
    assert run.guard.clamped_commands == 1
    assert run.log['applied_torque_nm'][0].tolist() == [50.0, -50.0]


def test_wall_clock_watchdog_stops_the_arm_and_only_a_newer_answer_releases_it():
    run = driver('wall')
    hold = gravity_hold(run)
    run.next_sample()
    run.take_command(hold, 0, 0)                 # answers tick 0
    for _ in range(25):                          # no command for 25 ticks
        run.apply_held()
        run.sample()
    assert run.guard.watchdog_trips == 1 and run.guard.stopping
    assert run.guard.events[0]['kind'] == 'command_watchdog'
    run.take_command(hold, 3 * DT_NS, 0)         # late: answers a sample before the stop
    assert run.late_commands == 1
    run.apply_held()
    assert run.guard.stopping
    run.sample()
    run.take_command(hold, run.tick * DT_NS, 0)  # answers the newest sample
    run.apply_held()
    assert not run.guard.stopping
    assert run.guard.watchdog_trips == 1


def test_before_the_first_command_the_driver_holds_the_arm():
    run = driver('wall')
    run.next_sample()
    for _ in range(300):                         # 0.3 s with no controller at all
        run.apply_held()
        run.sample()
    assert run.guard.stopping and run.guard.watchdog_trips == 0
    # the hold spring gives a little to the user force; a free arm would fall ~0.9 rad
    assert np.max(np.abs(run.plant.position_rad)) < 0.1


def ticks(run, n):
    for _ in range(n):
        run.apply_held()
        run.sample()


def test_a_first_command_just_inside_the_timeout_does_not_end_the_hold():
    # a first answer (to sample 6) that arrives at tick 26, 20 ticks old: released on
    # it, the watchdog would trip at tick 27 (docs/guides/wall-clock-stalls.md)
    run = driver('wall')
    hold = gravity_hold(run)
    run.next_sample()
    ticks(run, 26)
    run.take_command(np.array([9.0, 9.0]), 6 * DT_NS, 0)
    ticks(run, 2)
    assert run.log['plant_stop'][26] and run.log['plant_stop'][27]     # still the hold
    run.take_command(hold, 27 * DT_NS, 0)                               # caught up
    ticks(run, 3)
    assert run.guard.watchdog_trips == 0 and run.guard.events == []
    assert not run.log['plant_stop'][28]
    assert run.log['applied_torque_nm'][28].tolist() == hold.tolist()
    assert run.stats()['startup_hold_ticks'] == 28
    assert run.stats()['first_command_tick'] == 26


def test_no_caught_up_command_within_the_timeout_of_the_first_is_a_failed_start():
    run = driver('wall')
    timeout = run.guard.timeout_ticks
    run.next_sample()
    ticks(run, 30)
    run.take_command(np.array([9.0, 9.0]), 2 * DT_NS, 0)     # the first: stale
    ticks(run, timeout + 5)                                   # and nothing newer follows
    assert run.guard.watchdog_trips == 1
    (event,) = run.guard.events
    assert event['kind'] == 'command_watchdog'
    assert event['reason'] == f'no fresh command for {timeout + 1} ticks'
    assert run.guard.stopping


def test_estop_replaces_the_command_by_the_own_stop():
    run = driver()
    stamp, *_ = run.next_sample()
    assert run.engage_estop()
    run.take_command(np.array([30.0, 10.0]), stamp, 0)
    assert run.guard.stopping and run.guard.estop_ticks == 1
    assert run.log['applied_torque_nm'][0].tolist() != [30.0, 10.0]
    assert run.stop_status().startswith('emergency stop')
    assert run.reset_estop() and run.stop_status() is None


def test_own_position_limit_latches_a_stop():
    run = driver(plant={'initial_position_rad': [1.25, 0.0]})   # beyond +-1.2 rad
    stamp, *_ = run.next_sample()
    run.take_command(np.array([0.0, 0.0]), stamp, 0)
    assert run.guard.limit_stop_reason.startswith('mujoco driver: joint1 position 1.250')
    stamp, *_ = run.next_sample()
    run.take_command(np.array([0.0, 0.0]), stamp, 0)
    assert run.guard.stopping                        # latched
    assert [e['kind'] for e in run.stats()['safety_events']] == ['plant_limit_stop']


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
