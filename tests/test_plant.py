"""Tier 1: SimulatedPlant (mass change, seeded force, sensors) and ActuationDelay."""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from rehab_config.schema import load_config
from rehab_plant.actuation import ActuationDelay
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import SimulatedPlant

DT = 1e-3
ZERO_TICK = [(DT, np.zeros(2))]


def make_plant(scenario: str = 'circle', **plant_overrides) -> SimulatedPlant:
    overrides = {'/**': {'run': {'scenario': scenario}}, 'plant': plant_overrides}
    cfg = load_config(overrides=overrides)
    return SimulatedPlant(cfg.robot, cfg.plant, cfg.scenario, cfg.dt_s)


def force_sequence(plant: SimulatedPlant, ticks: int) -> np.ndarray:
    forces = []
    for _ in range(ticks):
        forces.append(plant.sample().force_n)
        plant.step(ZERO_TICK)
    return np.array(forces)


# ------------------------------------------------------------------- mass change
def test_mass_change_scenario_switches_dynamics_at_20_s():
    plant = make_plant('mass_change')
    q = np.zeros(2)
    # Before 20 s: Table 1, M(0) = [[a1 + 2 a2, a3 + a2], [., a3]] (see test_dynamics)
    assert_allclose(plant.arm(19.999).mass_matrix(q),
                    [[0.3596925, 0.086955], [0.086955, 0.0408425]], rtol=1e-13)
    # From 20 s: m = [3.0, 1.5], I_i = m_i l_i^2 / 4 = [0.091875, 0.0360375]
    # a1 = 3 * 0.030625 + 1.5 * 0.146525 + 0.091875 + 0.0360375 = 0.439575
    # a2 = 1.5 * 0.35 * 0.155 = 0.081375,  a3 = 1.5 * 0.024025 + 0.0360375 = 0.072075
    # M(0) = [[a1 + 2 a2, a3 + a2], [., a3]] = [[0.602325, 0.15345], [0.15345, 0.072075]]
    assert_allclose(plant.arm(20.0).mass_matrix(q),
                    [[0.602325, 0.15345], [0.15345, 0.072075]], rtol=1e-13)
    assert plant.arm(40.0) is plant.arm(20.0)
    assert plant.arm(0.0) is plant.arm(19.999)


def test_without_mass_change_the_dynamics_never_switch():
    plant = make_plant('circle')
    assert plant.arm(0.0) is plant.arm(20.0) is plant.arm(1e6)


def test_mass_change_gravity_scales_with_the_new_masses():
    plant = make_plant('mass_change')
    # g1 = (3 * 0.175 + 1.5 * 0.35) 9.81 = 1.05 * 9.81 = 10.3005, g2 = 1.5 * 0.155 * 9.81
    # = 2.280825; at q = 0: G = [g1 + g2, g2] = [12.581325, 2.280825]
    assert_allclose(plant.arm(20.0).gravity(np.zeros(2)), [12.581325, 2.280825], rtol=1e-13)


# ------------------------------------------------------------------- user force
def test_same_seed_gives_identical_force_sequences():
    a = force_sequence(make_plant(seed=3), 50)
    b = force_sequence(make_plant(seed=3), 50)
    assert_array_equal(a, b)


def test_different_seeds_give_different_force_sequences():
    a = force_sequence(make_plant(seed=3), 50)
    b = force_sequence(make_plant(seed=4), 50)
    assert not np.allclose(a, b)


def test_noise_is_shared_by_both_force_components():
    # f = [sin t + 1 + d, 2 cos t + 0.5 + d]: the same draw d enters both components.
    forces = force_sequence(make_plant(seed=0), 20)
    t = np.arange(20) * DT
    d1 = forces[:, 0] - (np.sin(t) + 1.0)
    d2 = forces[:, 1] - (2.0 * np.cos(t) + 0.5)
    assert_allclose(d1, d2, atol=1e-12)
    assert np.std(d1) > 0.1


def test_zero_noise_gives_the_paper_deterministic_force():
    plant = make_plant(user_force={'noise_std_n': 0.0})
    forces = force_sequence(plant, 2000)               # t_k = k dt over 2 s
    t = np.arange(2000) * DT
    # f(t) = [sin t + 1, 2 cos t + 0.5]
    assert_allclose(forces, np.column_stack([np.sin(t) + 1.0, 2.0 * np.cos(t) + 0.5]),
                    rtol=1e-14, atol=1e-14)


def test_zero_noise_force_at_t0_is_one_and_two_and_a_half():
    # t = 0: [sin 0 + 1, 2 cos 0 + 0.5] = [1, 2.5]
    assert_allclose(make_plant(user_force={'noise_std_n': 0.0}).sample().force_n, [1.0, 2.5])


# ------------------------------------------------------------------------ sensors
def test_position_noise_affects_only_the_measured_position():
    noisy = make_plant(position_noise_std_rad=0.01, seed=5)
    clean = make_plant(position_noise_std_rad=0.0, seed=5)
    torque = [(DT, np.array([3.0, -1.0]))]
    measured_diff = []
    for _ in range(30):
        mn, mc = noisy.sample(), clean.sample()
        assert_array_equal(mn.force_n, mc.force_n)        # independent noise streams
        assert_array_equal(mn.velocity_radps, mc.velocity_radps)
        assert_array_equal(mc.position_rad, clean.position_rad)
        measured_diff.append(mn.position_rad - noisy.position_rad)
        noisy.step(torque)
        clean.step(torque)
        assert_array_equal(noisy.position_rad, clean.position_rad)   # true states equal
        assert_array_equal(noisy.velocity_radps, clean.velocity_radps)
    measured_diff = np.array(measured_diff)
    assert 0.003 < np.std(measured_diff) < 0.03


def test_measurement_reports_tick_time_and_exact_velocity():
    plant = make_plant()
    plant.sample()
    plant.step([(DT, np.array([1.0, 0.5]))])
    m = plant.sample()
    assert (m.tick, m.t_s) == (1, pytest.approx(1e-3))
    assert_array_equal(m.velocity_radps, plant.velocity_radps)
    assert np.all(m.velocity_radps != 0.0)


def test_step_without_sample_raises():
    plant = make_plant()
    with pytest.raises(RuntimeError, match='without sample'):
        plant.step(ZERO_TICK)
    plant.sample()
    plant.step(ZERO_TICK)
    with pytest.raises(RuntimeError, match='without sample'):   # one sample per step
        plant.step(ZERO_TICK)


def test_step_integrates_with_the_sampled_force_and_given_torque():
    plant = make_plant(user_force={'noise_std_n': 0.0})
    arm = TwoLinkArm(load_config().robot)
    f = plant.sample().force_n                     # [1, 2.5] at t = 0
    plant.step([(DT, np.array([2.0, -1.0]))])
    expected = arm.rk4_step((0.0, 0.0, 0.0, 0.0), DT, 2.0, -1.0, *f)
    assert_array_equal((*plant.position_rad, *plant.velocity_radps), expected)


def test_torque_pieces_are_integrated_in_order():
    plant = make_plant(user_force={'noise_std_n': 0.0})
    arm = TwoLinkArm(load_config().robot)
    f = plant.sample().force_n
    plant.step([(0.3e-3, np.array([1.0, 0.0])), (0.7e-3, np.array([0.0, 1.0]))])
    s = arm.rk4_step((0.0, 0.0, 0.0, 0.0), 0.3e-3, 1.0, 0.0, *f)
    s = arm.rk4_step(s, 0.7e-3, 0.0, 1.0, *f)
    assert_array_equal((*plant.position_rad, *plant.velocity_radps), s)


def test_one_substep_tick_agrees_with_ten_substeps():
    # The class docstring's claim: 1 RK4 step per tick ~ a 10x finer integration.
    coarse = make_plant(user_force={'noise_std_n': 0.0})
    fine = make_plant(user_force={'noise_std_n': 0.0}, integrator_substeps=10)
    torque = [(DT, np.array([4.0, -2.0]))]
    for _ in range(100):
        coarse.sample()
        fine.sample()
        coarse.step(torque)
        fine.step(torque)
    assert_allclose(coarse.position_rad, fine.position_rad, rtol=0, atol=1e-9)
    assert_allclose(coarse.velocity_radps, fine.velocity_radps, rtol=0, atol=1e-8)


# --------------------------------------------------------------- ActuationDelay
def pieces(delay: ActuationDelay, torque) -> list[tuple[float, list[float]]]:
    return [(d, list(t)) for d, t in delay.segments(np.array(torque, dtype=float))]


def test_zero_latency_applies_the_new_torque_for_the_whole_tick():
    delay = ActuationDelay(0.0, DT)
    assert pieces(delay, [1.0, 2.0]) == [(DT, [1.0, 2.0])]
    assert pieces(delay, [3.0, 4.0]) == [(DT, [3.0, 4.0])]


def test_sub_tick_latency_splits_the_tick_previous_then_new():
    delay = ActuationDelay(0.3e-3, DT)
    # tick 0: zero acts for 0.3 ms, then tau_0 for 0.7 ms
    (d0, t0), (d1, t1) = pieces(delay, [1.0, 2.0])
    assert (d0, d1) == (pytest.approx(0.3e-3), pytest.approx(0.7e-3))
    assert (t0, t1) == ([0.0, 0.0], [1.0, 2.0])
    (d0, t0), (d1, t1) = pieces(delay, [3.0, 4.0])
    assert (d0, d1) == (pytest.approx(0.3e-3), pytest.approx(0.7e-3))
    assert (t0, t1) == ([1.0, 2.0], [3.0, 4.0])
    assert d0 + d1 == pytest.approx(DT, abs=1e-18)


def test_one_tick_latency_applies_the_previous_tick_torque():
    delay = ActuationDelay(1.0e-3, DT)
    assert pieces(delay, [1.0, 2.0]) == [(DT, [0.0, 0.0])]     # zeros before first command
    assert pieces(delay, [3.0, 4.0]) == [(DT, [1.0, 2.0])]
    assert pieces(delay, [5.0, 6.0]) == [(DT, [3.0, 4.0])]


def test_two_and_a_half_tick_latency():
    # 2.5 ms = 2 dt + 0.5 ms: tick k sees tau_{k-3} for 0.5 ms, then tau_{k-2} for 0.5 ms
    delay = ActuationDelay(2.5e-3, DT)
    assert (delay.whole_ticks, delay.remainder_s) == (2, pytest.approx(0.5e-3))
    taus = [[float(k + 1), -float(k + 1)] for k in range(6)]
    seen = [pieces(delay, tau) for tau in taus]
    zero = [0.0, 0.0]
    assert [[t for _, t in p] for p in seen] == [
        [zero, zero], [zero, zero], [zero, taus[0]],
        [taus[0], taus[1]], [taus[1], taus[2]], [taus[2], taus[3]]]
    for p in seen:
        assert [d for d, _ in p] == [pytest.approx(0.5e-3), pytest.approx(0.5e-3)]


def test_latency_that_is_a_float_multiple_of_dt_has_no_sliver_piece():
    # 3e-3 / 1e-3 = 3.0000000000000004 in floats: still exactly three whole ticks
    delay = ActuationDelay(3e-3, DT)
    assert (delay.whole_ticks, delay.remainder_s) == (3, 0.0)


@pytest.mark.parametrize('latency', [-1e-3, math.inf, math.nan])
def test_invalid_latency_raises(latency):
    with pytest.raises(ValueError, match='latency_s: expected a finite number >= 0'):
        ActuationDelay(latency, DT)


def test_command_clamp_equals_numpy_clip_and_counts_the_same():
    """RobotGuard.clamp works on floats (speed); it must give np.clip's values,
    NaN, infinities and signed zeros included, and count what np.clip would change."""
    from rehab_robot.guard import RobotGuard
    guard = RobotGuard(load_config().safety, np.zeros_like)
    limit = guard.limit
    rng = np.random.default_rng(0)
    cases = [*rng.normal(0.0, 2.0 * float(limit.max()), (2000, 2)),
             [math.nan, 1.0], [math.inf, -math.inf], [-0.0, 0.0], limit, -limit]
    for torque in map(np.asarray, cases):
        expected = np.clip(torque, -limit, limit)
        before = guard.clamped_commands
        got = guard.clamp(torque)
        assert_array_equal(got, expected)
        assert_array_equal(np.signbit(got), np.signbit(expected))
        assert guard.clamped_commands - before == int(bool(np.any(expected != torque)))
