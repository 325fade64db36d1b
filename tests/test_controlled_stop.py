"""Tier 1/2: the controlled stop (rehab_safety.stop), the plant's own stop and end stops.

Pure numpy, no ROS.  What is checked, and why:

* e-stop at 7 s during the paper's circle (offline loop, the same tick as the graph):
  the true arm is at rest (|q'_i| <= 2 x rest_velocity, the rest test is made on the
  *measured* velocity) within stop_time_s, and stays within the position and velocity
  limits until the end; category 0 (0 N m) lets it fall onto the end stop instead.
* energy: with no user force the kinetic energy K = 1/2 q'^T M q' may only decrease
  while braking (dK/dt = -q'^T D q' with the exact gravity model; see stop.py), here
  from a fast start (3, -8 rad/s) that also saturates the torque.
* the plant/driver side alone: when its command watchdog fires, or a joint passes its
  own limit under forged 40 N m commands, it brakes by itself and stays inside its range.
* end stops: a falling arm is caught near the stop; enabled end stops leave the paper's
  run bit for bit unchanged.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from configutil import stack_config
from rehab_closed_loop.loop import ClosedLoop
from rehab_hardware.interface import load_backend
from rehab_plant.actuation import ActuationDelay
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import SimulatedPlant, apply
from rehab_robot.robot_run import RobotRun
from rehab_safety.stop import ControlledStop

QUIET_USER = {'user_force': {'bias_n': [0.0, 0.0], 'sin_amplitude_n': [0.0, 0.0],
                             'cos_amplitude_n': [0.0, 0.0], 'noise_std_n': 0.0}}


config = functools.partial(stack_config, duration_s=10.0, settle_s=0.5)


def stop_changed(**stop):
    return {'safety': {'stop': stop}}


def run_with_estop(cfg, estop_at_s):
    """Offline closed loop; the e-stop is engaged at ``estop_at_s``.  Returns arrays."""
    loop = ClosedLoop(cfg)
    t, q, v, tau = [], [], [], []
    for k in range(cfg.ticks):
        if k == round(estop_at_s * cfg.rate_hz):
            loop.safety.engage_estop()
        rec = loop.tick()
        t.append(rec.measurement.t_s)
        q.append(rec.true_position_rad)
        v.append(rec.true_velocity_radps)
        tau.append(rec.result.torque_nm)
    return loop, np.array(t), np.array(q), np.array(v), np.array(tau)


@pytest.mark.parametrize('user', ['paper', 'quiet'])
def test_estop_at_7_s_brings_the_arm_to_rest_within_the_stop_time_and_within_limits(user):
    cfg = config(plant=QUIET_USER if user == 'quiet' else None)
    stop = cfg.safety.stop
    assert (stop.category, stop.after_stop) == (1, 'hold')   # the default
    loop, t, q, v, tau = run_with_estop(cfg, 7.0)
    after = t >= 7.0
    rest = loop.safety.stop.rest_reached_s
    assert loop.safety.stop.overruns == 0
    assert 7.0 < rest <= 7.0 + stop.stop_time_s
    held = t >= rest
    if user == 'quiet':
        assert np.max(np.abs(v[held])) <= 2 * stop.rest_velocity_radps
    else:
        # the paper's user keeps pushing (sin t + 1 + d, d ~ N(0, 1) per tick): the
        # hold spring gives way a little, and the arm stays near where it stopped
        assert np.max(np.abs(q[held] - q[held][0])) < 0.15
        assert np.max(np.abs(v[held])) < 0.3
    assert np.all(np.abs(q[after]) <= cfg.safety.position_limit_rad)
    assert np.all(np.abs(v[after]) <= cfg.safety.velocity_limit_radps)
    # held with power: the joint-1 torque carries the arm's weight (G1 ~ 7.6 N m)
    assert np.min(np.abs(tau[held, 0])) > 5.0
    assert loop.safety.events[0]['kind'] == 'estop'
    assert loop.safety.events[0]['t_s'] == pytest.approx(7.0)


def test_category_0_cuts_the_torque_and_the_arm_falls_onto_its_end_stop():
    cfg = config(shared=stop_changed(category=0))
    _, t, q, _, tau = run_with_estop(cfg, 7.0)
    after = t >= 7.0
    assert np.all(tau[after] == 0.0)
    lower = cfg.plant.end_stops.lower_rad[0]
    assert np.min(q[after, 0]) < -cfg.safety.position_limit_rad[0]   # it fell ...
    assert np.min(q[after, 0]) > lower - 0.1                          # ... onto the stop


def test_after_stop_zero_brakes_then_removes_the_torque():
    cfg = config(shared=stop_changed(after_stop='zero'))
    loop, t, _, _, tau = run_with_estop(cfg, 7.0)
    rest = loop.safety.stop.rest_reached_s
    assert 7.0 < rest <= 7.0 + cfg.safety.stop.stop_time_s
    assert np.any(tau[(t >= 7.0) & (t < rest)] != 0.0)
    assert np.all(tau[t > rest + 1e-9] == 0.0)


def kinetic_energy(arm: TwoLinkArm, q: np.ndarray, v: np.ndarray) -> float:
    return 0.5 * float(v @ arm.mass_matrix(q) @ v)


def test_energy_decreases_monotonically_while_braking_with_exact_gravity():
    """E = K + the capture spring's potential (once it has joined); see stop.py."""
    cfg = config(duration_s=1.0, mode='model_based',
                 plant={'initial_velocity_radps': [8.0, -15.0], **QUIET_USER})
    arm = TwoLinkArm(cfg.robot)
    loop, t, q, v, tau = run_with_estop(cfg, 0.0)
    stop = loop.safety.stop
    braking = t < stop.rest_reached_s
    k_hold = cfg.safety.stop.hold_stiffness_nm_per_rad
    kinetic = np.array([kinetic_energy(arm, qi, vi) for qi, vi in zip(q, v, strict=True)])
    energy = kinetic.copy()
    spring = t >= stop.captured_s
    offset = q[spring] - stop.capture_position_rad
    energy[spring] += 0.5 * np.sum(k_hold * offset ** 2, axis=1)
    steps = np.diff(energy[braking])
    assert braking.sum() > 20
    gravity1 = np.array([arm.gravity(qi)[0] for qi in q[:5]])
    brake_bound = cfg.safety.stop.max_brake_torque_nm[0]
    assert np.allclose(np.abs(tau[:5, 0] - gravity1), brake_bound)   # braking at its bound
    assert np.all(steps <= 1e-12), f'energy rose by {steps.max():.3e} J'
    assert kinetic[braking][-1] < 1e-3 * kinetic[0]


def test_a_stop_on_a_lost_sensor_cuts_the_torque():
    cfg = config()
    stop = ControlledStop(cfg.safety.stop, cfg.safety.torque_limit_nm,
                          TwoLinkArm(cfg.robot).gravity)
    stop.engage(0.0)
    assert np.all(stop.torque(0.0, np.array([np.nan, 0.0]), np.zeros(2)) == 0.0)


def plant_alone(cfg, command_nm, fresh: bool, ticks):
    """The robot side over the simulated arm, commanded only by ``command_nm``: sent
    once at tick 0, or (``fresh``) answering every sample, or (None) never."""
    run = RobotRun(cfg, 'wall', load_backend('sim'))
    q, v = [], []
    for k in range(ticks):
        run.sample()
        if command_nm is not None and (fresh or k == 0):
            run.hold_command(np.asarray(command_nm, float), None, k)
        run.apply_held()
        plant = run.backend.plant
        q.append(plant.position_rad)
        v.append(plant.velocity_radps)
    return run.guard, np.array(q), np.array(v)


def test_plant_watchdog_applies_its_own_controlled_stop():
    cfg = config(plant={'initial_velocity_radps': [2.0, -4.0]})
    timeout = cfg.safety.command_timeout_ticks
    # the last command (0 N m) arrived at tick 0; nothing after it
    guard, q, v = plant_alone(cfg, [0.0, 0.0], False, 1500)
    assert guard.watchdog_trips == 1
    assert guard.events[0]['kind'] == 'command_watchdog'
    assert guard.stop.overruns == 0
    assert np.max(np.abs(v[timeout + 1 + 500:])) <= 2 * cfg.safety.stop.rest_velocity_radps
    assert np.all(np.abs(q) < cfg.safety.plant_position_upper_rad)


def test_plant_stops_forged_commands_at_its_own_limits():
    cfg = config()
    guard, q, v = plant_alone(cfg, [40.0, 40.0], True, 3000)
    assert guard.limit_stop_reason.startswith('plant: joint')
    assert guard.events[0]['kind'] == 'plant_limit_stop'
    assert np.all(np.abs(v) <= np.asarray(cfg.safety.plant_velocity_limit_radps) + 1.0)
    # it brakes to rest inside the mechanical range, not at the end stop
    assert np.all(np.abs(q) < cfg.plant.end_stops.upper_rad)
    assert np.max(np.abs(v[-500:])) <= 2 * cfg.safety.stop.rest_velocity_radps


def test_end_stop_catches_a_falling_arm():
    cfg = config(plant=QUIET_USER)
    plant = SimulatedPlant.from_config(cfg)
    delay = ActuationDelay(0.0, cfg.dt_s)
    low = []
    for _ in range(3000):
        plant.sample()
        apply(plant, delay, np.zeros(2))
        low.append(plant.position_rad[0])
    lower = cfg.plant.end_stops.lower_rad[0]
    assert min(low) < lower                       # it reached the stop ...
    assert min(low) > lower - 0.05                # ... and the stiff contact held it
    assert abs(low[-1] - lower) < 0.05            # resting on it


def test_end_stops_leave_the_paper_run_bit_for_bit_unchanged():
    on = ClosedLoop(config(duration_s=3.0)).run()[0]
    off = ClosedLoop(config(duration_s=3.0, plant={'end_stops': {'enabled': False}})).run()[0]
    assert np.array_equal(on.position_rad, off.position_rad)
    assert np.array_equal(on.torque_nm, off.torque_nm)


def test_before_the_first_command_the_plant_holds_the_arm_without_a_watchdog_trip():
    cfg = config(plant=QUIET_USER)
    guard, q, v = plant_alone(cfg, None, False, 1000)
    assert guard.watchdog_trips == 0 and guard.events == []
    assert np.max(np.abs(q)) < 0.05           # held near where it started, not fallen
