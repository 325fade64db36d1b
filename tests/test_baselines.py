"""The three baseline laws (rehab_controller.baselines): tier 1 against hand-derived
values, then the law tests the paper's laws pass: offline closed loop, batched (the
laws are in the default laws table, so tests/test_batch.py's MODES cases hold each
batch within 1e-9 of its single runs) and the lockstep graph equal to offline.

Table 1 (tests/test_dynamics.py): a1 = 0.2674675, a2 = 0.0461125, a3 = 0.0408425 kg m^2,
g1 = 6.351975, g2 = 1.2924675 N m, so at q = 0: M11 = a1 + 2 a2 = 0.3596925,
M22 = a3 = 0.0408425 kg m^2.
"""
from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from graphutil import ROOT
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.errors import ConfigError
from rehab_config.schema import load_config
from rehab_controller.baselines import (
    ComputedTorqueLaw,
    PIDLaw,
    SlotineLiLaw,
    nominal_inertia,
    pid_gains,
)
from rehab_controller.laws import ModelBasedLaw
from rehab_controller.reference import ReferenceSample
from rehab_plant.dynamics import (
    ARRAYS,
    FLOATS,
    ArmConstants,
    base_parameters,
    regressor,
    rigid_body_terms,
)

BASELINES = ('pid', 'computed_torque', 'slotine_li')
THETA = (0.2674675, 0.0461125, 0.0408425, 6.351975, 1.2924675)
M11_0, M22_0 = 0.3596925, 0.0408425
DT = 1e-3


def cfg_of(mode: str, **run):
    return load_config(overrides={'/**': {'run': {'mode': mode, **run}}})


def ref_sample(q, v=(0.0, 0.0), a=(0.0, 0.0)) -> ReferenceSample:
    return ReferenceSample(np.array(q, dtype=float), np.array(v, dtype=float),
                           np.array(a, dtype=float))


# ------------------------------------------------------------------- the regressor
def test_the_base_parameters_are_table_1s():
    assert_allclose(base_parameters(ArmConstants.of(load_config().robot)), THETA, rtol=1e-12)


@pytest.mark.parametrize('seed', range(5))
def test_regressor_times_the_true_parameters_is_m_b_plus_c_x_plus_g(seed):
    rng = np.random.default_rng(seed)
    q1, q2, v1, v2, x1, x2 = rng.uniform(-3.0, 3.0, 6)
    b1, b2 = rng.uniform(-50.0, 50.0, 2)
    k = ArmConstants.of(load_config().robot)
    m11, m12, m22, n1, n2 = rigid_body_terms(FLOATS, k, q1, q2, v1, v2, x1, x2, 0.0, 0.0)
    row1, row2 = regressor(FLOATS, q1, q2, v1, v2, x1, x2, b1, b2)
    assert np.dot(row1, THETA) == pytest.approx(m11 * b1 + m12 * b2 + n1, abs=1e-12)
    assert np.dot(row2, THETA) == pytest.approx(m12 * b1 + m22 * b2 + n2, abs=1e-12)


def test_regressor_on_arrays_is_the_floats_elementwise():
    rng = np.random.default_rng(7)
    args = rng.uniform(-2.0, 2.0, (8, 4))
    rows = regressor(ARRAYS, *args)
    for b in range(4):
        one = regressor(FLOATS, *args[:, b].tolist())
        assert_allclose(np.array(rows)[:, :, b], np.array(one), rtol=0, atol=1e-15)


def test_regressor_by_hand_at_q2_90_degrees():
    # q = (0, pi/2), v = (1, 2), x = (3, 4), b = (5, 6): c2 = 0, s2 = 1, c1 = 1, c12 = 0
    row1, row2 = regressor(FLOATS, 0.0, math.pi / 2, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert_allclose(row1, [5.0, -(2.0 * 3.0 + 3.0 * 4.0), 6.0, 1.0, 0.0], atol=1e-15)
    assert_allclose(row2, [0.0, 1.0 * 3.0, 11.0, 0.0, 0.0], atol=1e-15)


# ------------------------------------------------------------------------------ PID
def test_pid_gains_follow_the_bandwidth_rule_by_hand():
    assert nominal_inertia(load_config().robot, (0.0, 0.0)) == pytest.approx((M11_0, M22_0))
    kp, kd, ki = pid_gains(M11_0, 50.0, 1.0, 4.0)
    assert (kp, kd, ki) == pytest.approx((M11_0 * 2500.0, M11_0 * 100.0, M11_0 * 31250.0))
    law = PIDLaw.from_config(cfg_of('pid'))
    assert (law.kp1, law.kd1, law.ki1) == pytest.approx((899.23, 35.969, 11240.4), rel=1e-4)
    assert (law.kp2, law.kd2, law.ki2) == pytest.approx((102.11, 4.0843, 1276.3), rel=1e-4)


def test_pid_first_tick_is_pd_plus_nominal_gravity_and_integrates_the_error():
    law = PIDLaw.from_config(cfg_of('pid'))
    q, v = (0.1, -0.2), (0.5, 0.0)
    out = law.update(0.0, q, v, ref_sample((0.12, -0.25), (0.4, 0.1)), None, DT)
    e, de = (0.02, -0.05), (-0.1, 0.1)
    g1 = THETA[3] * math.cos(0.1) + THETA[4] * math.cos(-0.1)
    g2 = THETA[4] * math.cos(-0.1)
    assert out.torque_nm[0] == pytest.approx(law.kp1 * e[0] + law.kd1 * de[0] + g1, abs=1e-9)
    assert out.torque_nm[1] == pytest.approx(law.kp2 * e[1] + law.kd2 * de[1] + g2, abs=1e-9)
    assert (law.ui1, law.ui2) == pytest.approx((law.ki1 * DT * e[0], law.ki2 * DT * e[1]))


def test_pid_integral_is_clamped_to_its_limit():
    # a huge torque limit: only the integral's own clamp acts; 1 s of a 0.05 rad error
    # would integrate to Ki * 0.05 = 562 N m on joint 1
    law = PIDLaw(PIDLaw.from_config(cfg_of('pid')).gains, load_config().robot, (1e6, 1e6))
    for k in range(1000):
        law.update(k * DT, (0.0, 0.0), (0.0, 0.0), ref_sample((0.05, -0.05)), None, DT)
        assert abs(law.ui1) <= 10.0 and abs(law.ui2) <= 10.0
    assert (law.ui1, law.ui2) == (10.0, -10.0)


def test_pid_integral_holds_while_the_command_saturates_the_same_way():
    law = PIDLaw.from_config(cfg_of('pid'))    # torque limit 50 N m
    # Kp1 * 0.1 = 90 N m: saturated upwards, and the error pushes further up: held
    law.update(0.0, (0.0, 0.0), (0.0, 0.0), ref_sample((0.1, 0.0)), None, DT)
    assert law.ui1 == 0.0
    law.update(0.0, (0.0, 0.0), (0.0, 0.0), ref_sample((-0.1, 0.0)), None, DT)
    assert law.ui1 == 0.0                      # saturated downwards, error downwards: held
    # saturated upwards by the damping (Kd1 * 1.5 = 54 N m) while the error is negative:
    # integrating brings the command back, so it integrates
    law.ui1 = 5.0
    law.update(0.0, (0.0, 0.0), (-1.5, 0.0), ref_sample((-0.001, 0.0)), None, DT)
    assert law.ui1 == pytest.approx(5.0 - law.ki1 * DT * 0.001)
    law.update(0.0, (0.0, 0.0), (0.0, 0.0), ref_sample((0.001, 0.0)), None, DT)
    assert law.ui1 == pytest.approx(5.0)       # unsaturated: integrates (back up)


# ------------------------------------------------------------------ computed torque
def test_computed_torque_with_the_exact_model_is_law_21_without_force():
    cfg = cfg_of('computed_torque')
    ct = ComputedTorqueLaw.from_config(cfg)
    exact = ModelBasedLaw(cfg.gain_set, cfg.robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v, qd, vd, ad = (rng.uniform(-1.0, 1.0, 2) for _ in range(5))
        ref = ref_sample(qd, vd, ad)
        assert_allclose(ct.update(0.0, q, v, ref, None, DT).torque_nm,
                        exact.update(0.0, q, v, ref, (0.0, 0.0), DT).torque_nm, atol=1e-12)


def test_computed_torque_is_never_told_of_the_mass_change():
    cfg = cfg_of('computed_torque', scenario='mass_change')
    assert cfg.controller.model_based_knows_mass_change
    ct = ComputedTorqueLaw.from_config(cfg)
    assert ct.model_at(30.0) == ArmConstants.of(cfg.robot)
    assert not cfg.law.uses_force


# ------------------------------------------------------------------------ Slotine-Li
def test_slotine_li_first_tick_and_update_by_hand():
    cfg = cfg_of('slotine_li')
    law = SlotineLiLaw.from_config(cfg)
    gains = cfg.gain_set
    assert_allclose(law.theta, THETA, rtol=1e-12)       # starts at the nominal model
    q, v, qd, vd, ad = (0.1, -0.2), (0.5, 0.3), (0.12, -0.25), (0.4, 0.1), (1.0, -2.0)
    out = law.update(0.0, q, v, ref_sample(qd, vd, ad), None, DT)
    lam, kd = gains.k1, gains.k2
    vr = [vd[i] - lam[i] * (q[i] - qd[i]) for i in range(2)]
    ar = [ad[i] - lam[i] * (v[i] - vd[i]) for i in range(2)]
    s = [v[i] - vr[i] for i in range(2)]
    # with theta_hat = theta: Y theta - K_D s = M q_r'' + C q_r' + G - K_D s
    m11, m12, m22, n1, n2 = rigid_body_terms(FLOATS, ArmConstants.of(cfg.robot), *q, *v,
                                             *vr, 0.0, 0.0)
    assert out.torque_nm[0] == pytest.approx(m11 * ar[0] + m12 * ar[1] + n1 - kd[0] * s[0])
    assert out.torque_nm[1] == pytest.approx(m12 * ar[0] + m22 * ar[1] + n2 - kd[1] * s[1])
    assert_allclose(out.errors.z2, s, atol=1e-12)
    rows = np.array(regressor(FLOATS, *q, *v, *vr, *ar))
    expected = np.array(THETA) - DT * gains.adaptation_gain * (rows.T @ np.array(s))
    assert_allclose(law.theta, expected, rtol=1e-12)


def test_slotine_li_projection_keeps_the_estimates_in_their_box():
    cfg = cfg_of('slotine_li')
    gains = cfg.gain_set.replace(adaptation_gain=[1e6] * 5)
    law = SlotineLiLaw(gains, cfg.robot)
    low, high = gains.parameter_box
    for k in range(200):
        law.update(k * DT, (0.3 * math.sin(k), -0.2), (5.0 * math.cos(k), 3.0),
                   ref_sample((0.0, 0.0)), None, DT)
        theta = np.array(law.theta)
        assert np.all(theta >= low * np.array(THETA) * (1 - 1e-12))
        assert np.all(theta <= high * np.array(THETA) * (1 + 1e-12))
    assert np.any(np.isclose(theta, low * np.array(THETA)) |
                  np.isclose(theta, high * np.array(THETA)))     # the box did act


def test_slotine_li_refuses_a_box_without_the_nominal_model():
    cfg = cfg_of('slotine_li')
    with pytest.raises(ConfigError, match='parameter_box'):
        SlotineLiLaw(cfg.gain_set.replace(parameter_box=[1.5, 4.0]), cfg.robot)


@pytest.mark.parametrize('profile, budget_s', [('paper', 2.5e-3), ('deployment', 5e-3)])
def test_the_baseline_gains_follow_their_rules(profile, budget_s):
    # config comments: w = pi / (24 tau) rounded; Slotine-Li Lambda = w, K_D = M_ii w,
    # Gamma of g_i = K_D,i^2 / (10 M_ii) (rounded to 3 digits in the file)
    controller = load_config().controller
    pid = controller.gain_set(profile, 'pid')
    w = pid.bandwidth_radps
    assert_allclose(w, math.pi / (24.0 * budget_s), rtol=0.05)
    sl = controller.gain_set(profile, 'slotine_li')
    inertia = np.array([M11_0, M22_0])
    assert_allclose(sl.k1, w)
    assert_allclose(sl.k2, inertia * w, rtol=2e-3)
    assert_allclose(sl.adaptation_gain[3:], sl.k2 ** 2 / (10.0 * inertia), rtol=5e-3)


def test_the_baselines_declare_what_they_read():
    flags = {mode: (cfg_of(mode).law.uses_force, cfg_of(mode).law.uses_velocity_estimate,
                    cfg_of(mode).law.adapts) for mode in BASELINES}
    assert flags == {'pid': (False, False, False), 'computed_torque': (False, False, False),
                     'slotine_li': (False, True, False)}


# ------------------------------------------------------------------ the closed loops
# rms / max error bounds [rad] over t >= 5 s; measured (commit of this test) on the
# circle: pid 0.13, 0.51 / 0.45, 1.7 mrad; slotine_li 0.16, 0.82 / 0.43, 2.2 mrad;
# computed_torque 13, 6.2 / 21, 10 mrad (the unmeasured user force: J^T f ~ 1-2 N m
# against law (21)'s stiffness ~ K1 K2 + 1 = 81 N m/rad)
CIRCLE_BOUNDS = {'pid': (1.5e-3, 4e-3), 'slotine_li': (1.5e-3, 4e-3),
                 'computed_torque': (20e-3, 30e-3)}


@functools.cache
def closed_loop(mode: str, scenario: str, duration_s: float):
    cfg = load_config(overrides={'/**': {'run': {'mode': mode, 'scenario': scenario,
                                                 'duration_s': duration_s,
                                                 'settle_s': 5.0}}})
    return ClosedLoop(cfg).run()


@pytest.mark.parametrize('mode', BASELINES)
def test_each_baseline_tracks_the_circle_offline(mode):
    traj, summary = closed_loop(mode, 'circle', 20.0)
    rms_bound, max_bound = CIRCLE_BOUNDS[mode]
    assert summary['mode'] == mode and summary['stable'], summary
    assert np.isfinite(traj.torque_nm).all()
    assert max(summary['rms_error_rad']) < rms_bound, summary['rms_error_rad']
    assert max(summary['max_abs_error_rad']) < max_bound, summary['max_abs_error_rad']
    assert 7.0 < summary['torque_max_nm'][0] < 14.0       # joint 1 carries the arm


@pytest.mark.parametrize('mode', BASELINES)
def test_each_baseline_holds_the_step(mode):
    traj, summary = closed_loop(mode, 'step', 10.0)
    final = np.abs(traj.position_rad[-1000:] - traj.reference_rad[-1000:]).mean(axis=0)
    assert summary['stable'] and final.max() < CIRCLE_BOUNDS[mode][0], final


@pytest.mark.slow
@pytest.mark.parametrize('mode', ['pid', 'slotine_li'])
def test_the_integral_and_the_adaptive_baseline_take_the_mass_change(mode):
    # +4.9 N m of gravity on joint 1 at 20 s: the integral / theta_hat take it up
    traj, summary = closed_loop(mode, 'mass_change', 40.0)
    late = np.abs(traj.position_rad - traj.reference_rad)[traj.t_s >= 30.0].max(axis=0)
    assert summary['stable'] and late.max() < 4e-3, late


@pytest.mark.slow
def test_computed_torque_with_the_wrong_mass_leaves_the_stability_bound():
    # the nominal model misses the +4.9 N m: at K1 K2 + 1 = 81 N m/rad that is ~60 mrad
    traj, summary = closed_loop('computed_torque', 'mass_change', 40.0)
    late = np.abs(traj.position_rad - traj.reference_rad)[traj.t_s >= 30.0].max(axis=0)
    assert not summary['stable'] and late[0] > 0.05 and np.isfinite(traj.torque_nm).all()


@pytest.mark.graph
@pytest.mark.parametrize('mode', BASELINES)
def test_each_baseline_runs_in_the_lockstep_graph_as_offline(mode, graph_matches_offline):
    summary, _ = graph_matches_offline(['--mode', mode, '--duration', '1.5', '--settle',
                                        '0.5', '--seed', '3'])
    assert summary['mode'] == mode and summary['ticks'] == 1500


def test_the_comparison_page_s_torque_rate_is_the_rms_of_the_tick_differences(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / 'scripts'))
    import baselines as page  # scripts/baselines.py
    # tau_1 = 0, 1, 3, 6 N m at dt = 0.5 s: rates 2, 4, 6 N m/s at t = 0.5, 1, 1.5 s
    traj = SimpleNamespace(t_s=np.array([0.0, 0.5, 1.0, 1.5]),
                           torque_nm=np.array([[0.0, 1.0], [1.0, 1.0], [3.0, 1.0],
                                               [6.0, 1.0]]))
    assert page.torque_rate_rms(traj, 0.5, 1.0) == pytest.approx([math.sqrt(26.0), 0.0])
