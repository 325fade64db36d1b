"""Tier 2: the offline closed loop (ClosedLoop) against the claims of the paper's Section 4.

What the paper claims (its figures carry no numbers, so these sentences are all we have):

C1  "all the three kinds of control (21), (23) and (42) can successfully track the
    desired trajectory, where the system error is converging to a small value close
    to zero" (circle q_d = 0.14 [sin 0.5t, cos 0.5t], Figs. 3-4, 7b).
C2  "The control inputs are varying from -5Nm to 14Nm" (Fig. 6), after the transient.
C3  "boundedness of the adaptation weights" (Figs. 7a, 12a).
C4  mass change at 20 s: "although the error has an abrupt change at the time of 20
    second, all the three kinds of control ... can successfully track ... and the
    system error is converging to a small value close to zero" (Figs. 8-9, 12b).
C5  step q_d = [0.14, 0.14]: "the proposed control can also track the step reference
    successfully" (Figs. 13-14).

Thresholds, and where they come from:

* "Small value close to zero" (C1, C4, C5): rms of q - q_d over t >= settle (5 s) below
  5 % of the reference amplitude, 0.05 * 0.14 = 7.0 mrad per joint, and the largest
  error below 10 % (14 mrad).  The summary's own `stable` bound (50 mrad) only says
  "did not blow up"; 7 mrad is a real tracking requirement.  Measured (seed 0, paper
  gains): model-based < 1e-6 rad; state feedback 4.0 mrad (circle), 5.9 (mass change),
  4.1 (step), all on joint 1; output feedback 0.7-1.3 mrad.  State feedback on joint 1
  is the binding case: with the NN term ~1e-3 Nm (basis values ~e^-8, FIELD-NOTES), its
  error is the P-D residual of the gravity load, about G1 / (1 + K1 K2) ~ 7.6 / 1501.
  That residual grows with the load, so after the mass change (G1(0): 7.64 -> 12.58 Nm,
  x1.65) both bounds are scaled by that ratio: 11.5 mrad rms, 23 mrad max.  Measured
  there: 7.1 mrad rms over the last period (state feedback, joint 1), 8.3 mrad max.
* Torque (C2) over t >= 1 s (the summary's window; the first commanded torque exceeds
  200 Nm, FIELD-NOTES "Initial transient"): the paper's -5..14 Nm widened by 5 Nm on each
  side, i.e. [-10, 19] Nm.  The 5 Nm: our d(t) is N(0, 1) drawn per 1 ms tick, so over
  40 000 ticks it reaches about +-4.5 N, not the paper's quoted -0.783..0.818; through
  J^T (|J| <= l1 + l2 = 0.66 m) that is up to ~2.4 Nm more, and the remaining ~2.5 Nm
  covers what the paper leaves open (l_ci, g, its l_c2 typo moves G1 by 0.4 Nm).  With
  the mass change the upper end also rises by the extra gravity load of joint 1,
  G1'(0) - G1(0) = 12.58 - 7.64 = 4.94 Nm (computed below from the config), so [-10, 23.9].
  Measured: -5.75 (state feedback, tau2) .. 12.0 Nm nominal, up to 16.5 Nm with the change.
  The range must also be the real one: joint 1 holds the arm up, so its torque must
  reach at least 90 % of the smallest gravity load G1(q_d(t)) on the path (~7.5 Nm).
* Weights (C3): the update (25)/(43) is W_{k+1} = (1 - dt Gamma sigma) W_k
  - dt Gamma S(Z_k) z2_k.  Because the 256 centres are the corners of {-1, 1}^8,
  ||S(Z)||^2 = prod_j sum_{mu=+-1} exp(-2 (Z_j - mu)^2 / eta^2) <= f_max^8 with f_max the
  largest per-coordinate factor (~1.0003), so ||W|| can never exceed the first-order
  filter of dt Gamma f_max^4 |z2| with pole 1 - dt Gamma sigma.  We check that bound on
  the logged z2 (it is what "bounded" means here) and a plain ceiling of 0.5, three
  times the largest norm seen (0.144, state feedback, mass change).
* Mass change (C4): the circle has period P = 4 pi s, so the error at t compared with
  the error at t - P has the same reference and differs only by the plant.  "Abrupt
  change": mean ||e|| over [20, 21] s at least 1.3 x that over [20 - P, 21 - P]
  (measured 1.83 state feedback, 1.67 output feedback).  "Converging": the transient
  dies out, i.e. ||e(t)|| matches ||e(t + P)|| (the new periodic steady state) to
  within 10 % of the error level on [24, 40 - P], the last period is not larger than
  the first one after the change (+10 %), and its rms stays below the load-scaled
  11.5 mrad of C1.
  NOT met (xfail below): the error does not come back to its pre-change level; the
  last period's mean is 1.82 x (state feedback) and 1.66 x (output feedback) the
  period before 20 s, because the tiny NN term cannot learn the +65 % gravity load.
* Step (C5): the mean |e| over the last second below 5 % of the step (7 mrad).

Plus what FIELD-NOTES predicts for a 1 kHz sampled loop: forward Euler diverges,
the paper's output-feedback gains do not survive a 0.1 ms latency, the deployment
gains survive 1 ms, the paper's state-feedback gains survive 0.25 ms but not 1 ms.

Cost: every run is cached per module; about 20 runs, 10-40 s of simulated time each.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from scipy.signal import lfilter

from rehab_analysis.summary import TORQUE_WINDOW_START_S
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.schema import MODES, load_config
from rehab_plant.dynamics import TwoLinkArm

NN_MODES = ('state_feedback', 'output_feedback')
# the paper's claims are of the paper's laws; the baselines' are tests/test_baselines.py's
PAPER_MODES = ('model_based', *NN_MODES)
SCENARIOS = ('circle', 'mass_change', 'step')
# Shortest durations that still hold each claim: circle 20 s = settle (5 s) plus more
# than one period (4 pi = 12.6 s); mass change needs the paper's full 40 s (change at
# 20 s, then more than a period); the step has settled well before 10 s.
DURATION_S = {'circle': 20.0, 'mass_change': 40.0, 'step': 10.0}
# the 40 s mass-change runs are the paper's whole claim run: make test, not make check
SLOW = pytest.mark.slow
SCENARIO_CASES = ('circle', pytest.param('mass_change', marks=SLOW), 'step')
SETTLE_S = 5.0
AMPLITUDE_RAD = 0.14                      # circle amplitude and step height
RMS_BOUND_RAD = 0.05 * AMPLITUDE_RAD      # 7.0 mrad
MAX_BOUND_RAD = 0.10 * AMPLITUDE_RAD      # 14 mrad
PAPER_TORQUE_NM = (-5.0, 14.0)
TORQUE_MARGIN_NM = 5.0
PERIOD_S = 4.0 * math.pi                  # circle: w = 0.5 rad/s
CHANGE_S = 20.0


def _overrides(mode, scenario, duration_s, gains, latency_ms, seed, discretization, settle_s,
               network='paper'):
    return {'/**': {'run': {'mode': mode, 'scenario': scenario, 'duration_s': duration_s,
                            'settle_s': settle_s, 'gains': gains, 'latency_ms': latency_ms,
                            'network': network}},
            'plant': {'seed': seed},
            'observer': {'discretization': discretization}}


def simulate(mode, scenario, duration_s, gains='paper', latency_ms=0.0, seed=0,
             discretization='zoh_newest', settle_s=SETTLE_S, network='paper'):
    """One offline run: (config, trajectory, summary).  Not cached."""
    cfg = load_config(overrides=_overrides(mode, scenario, duration_s, gains, latency_ms,
                                           seed, discretization, settle_s, network))
    with np.errstate(over='ignore', invalid='ignore'):   # the Euler run overflows on purpose
        traj, summary = ClosedLoop(cfg).run()
    return cfg, traj, summary


run = functools.cache(simulate)           # shared by the tests; never mutate the results


def paper_run(mode, scenario):
    return run(mode, scenario, DURATION_S[scenario])


def error_norm(traj) -> np.ndarray:
    return np.linalg.norm(traj.position_rad - traj.reference_rad, axis=1)


def gravity_load_ratio(cfg) -> float:
    """G1(0) after the scenario's mass change over G1(0) before (1 without a change)."""
    zero = np.zeros(2)
    nominal = TwoLinkArm(cfg.robot).gravity(zero)[0]
    if not cfg.scenario.has_mass_change:
        return 1.0
    masses = cfg.scenario.mass_change_link_mass_kg
    return float(TwoLinkArm(cfg.robot.with_masses(masses)).gravity(zero)[0] / nominal)


def error_bounds(cfg) -> tuple[float, float]:
    """(rms, max) error bounds [rad]: 5 % / 10 % of 0.14 rad, scaled by the load."""
    ratio = gravity_load_ratio(cfg)
    return RMS_BOUND_RAD * ratio, MAX_BOUND_RAD * ratio


def window(traj, values, start_s, end_s):
    t = traj.t_s
    return values[(t >= start_s - 1e-9) & (t < end_s - 1e-9)]


# ---------------------------------------------------------------- C1, C4, C5: tracking
@pytest.mark.parametrize('scenario', SCENARIO_CASES)
@pytest.mark.parametrize('mode', PAPER_MODES)
def test_every_law_tracks_every_scenario_to_a_small_error(mode, scenario):
    cfg, traj, summary = paper_run(mode, scenario)
    rms_bound, max_bound = error_bounds(cfg)
    assert summary['stable'], summary
    assert np.all(np.isfinite(traj.position_rad)) and np.all(np.isfinite(traj.torque_nm))
    assert max(summary['rms_error_rad']) < rms_bound, summary['rms_error_rad']
    assert max(summary['max_abs_error_rad']) < max_bound, summary['max_abs_error_rad']
    # "converging": the initial error (0.14 rad on joint 2 at t = 0) is gone.
    assert max(summary['max_abs_error_rad']) < 0.2 * float(error_norm(traj)[0])


# ------------------------------------------------------------------------- C2: torque
def _gravity_load_increase_nm(cfg) -> float:
    scenario = cfg.scenario
    if not scenario.has_mass_change:
        return 0.0
    zero = np.zeros(2)
    nominal = TwoLinkArm(cfg.robot).gravity(zero)[0]
    changed = TwoLinkArm(cfg.robot.with_masses(scenario.mass_change_link_mass_kg)).gravity(zero)
    return float(changed[0] - nominal)


@pytest.mark.parametrize('scenario', SCENARIO_CASES)
@pytest.mark.parametrize('mode', PAPER_MODES)
def test_torque_after_the_transient_is_in_the_papers_range(mode, scenario):
    cfg, traj, summary = paper_run(mode, scenario)
    extra = _gravity_load_increase_nm(cfg)
    if scenario == 'mass_change':
        assert extra == pytest.approx(4.94, abs=0.01)   # 12.58 - 7.64 Nm at q = 0
    low = PAPER_TORQUE_NM[0] - TORQUE_MARGIN_NM
    high = PAPER_TORQUE_NM[1] + TORQUE_MARGIN_NM + extra
    assert min(summary['torque_min_nm']) >= low, summary['torque_min_nm']
    assert max(summary['torque_max_nm']) <= high, summary['torque_max_nm']
    # and it is the real torque: joint 1 carries the weight of both links.
    arm = TwoLinkArm(cfg.robot)
    refs = window(traj, traj.reference_rad, TORQUE_WINDOW_START_S, math.inf)
    g1_min = min(arm.gravity(q)[0] for q in refs[::100])
    assert g1_min > 7.0
    assert summary['torque_max_nm'][0] >= 0.9 * g1_min


# ------------------------------------------------------------------------ C3: weights
def _basis_norm_bound(cfg) -> float:
    """max ||S(Z)|| over all Z, from the product structure of the corner centres."""
    nn = cfg.controller.nn
    z = np.linspace(-3.0, 3.0, 60001)
    c = nn.center_magnitude
    factor = (np.exp(-2.0 * (z - c) ** 2 / nn.eta_squared)
              + np.exp(-2.0 * (z + c) ** 2 / nn.eta_squared))
    return float(np.sqrt(factor.max()) ** 8)


@pytest.mark.parametrize('scenario', SCENARIO_CASES)
@pytest.mark.parametrize('mode', NN_MODES)
def test_adaptive_weights_stay_bounded(mode, scenario):
    cfg, traj, summary = paper_run(mode, scenario)
    s_max = _basis_norm_bound(cfg)
    assert 1.0 <= s_max < 1.01
    norms = traj.weight_norm
    assert np.all(np.isfinite(norms))
    assert norms.max() < 0.5, norms.max(axis=0)
    nn, dt = cfg.controller.nn, cfg.dt_s
    for i in range(2):
        decay = 1.0 - dt * nn.gamma[i] * nn.sigma[i]
        bound = lfilter([dt * nn.gamma[i] * s_max], [1.0, -decay], np.abs(traj.z2_radps[:, i]))
        assert np.all(norms[:, i] <= bound * (1.0 + 1e-9) + 1e-12), i
    assert summary['weight_norm_final'] == pytest.approx(list(norms[-1]))


def test_model_based_law_has_no_weights():
    _, traj, _ = paper_run('model_based', 'circle')
    assert np.all(traj.weight_norm == 0.0)


# ------------------------------------------------------------------- C4: mass change
def _period_shift_ticks(cfg) -> int:
    return int(round(PERIOD_S / cfg.dt_s))


@SLOW
@pytest.mark.parametrize('mode', NN_MODES)
def test_mass_change_makes_the_error_jump_at_20_s(mode):
    _, traj, _ = paper_run(mode, 'mass_change')
    e = error_norm(traj)
    after = window(traj, e, CHANGE_S, CHANGE_S + 1.0).mean()
    same_phase_before = window(traj, e, CHANGE_S - PERIOD_S, CHANGE_S + 1.0 - PERIOD_S).mean()
    assert after >= 1.3 * same_phase_before, (after, same_phase_before)


@SLOW
@pytest.mark.parametrize('mode', NN_MODES)
def test_mass_change_error_converges_again(mode):
    cfg, traj, _ = paper_run(mode, 'mass_change')
    e = error_norm(traj)
    n = _period_shift_ticks(cfg)
    k_end = len(e)
    first = window(traj, e, CHANGE_S, CHANGE_S + PERIOD_S)
    last = e[k_end - n:]
    # transient over: e(t) agrees with e(t + P) on [24, 40 - P]
    k24 = int(round(24.0 / cfg.dt_s))
    excess = np.abs(e[k24:k_end - n] - e[k24 + n:k_end])
    assert excess.mean() < 0.1 * last.mean(), (excess.mean(), last.mean())
    # not growing, and small
    assert last.max() <= 1.1 * first.max(), (last.max(), first.max())
    last_err = traj.position_rad[k_end - n:] - traj.reference_rad[k_end - n:]
    assert gravity_load_ratio(cfg) == pytest.approx(1.646, abs=1e-3)
    assert np.sqrt(np.mean(last_err ** 2, axis=0)).max() < error_bounds(cfg)[0]


def mass_change_levels(cfg, traj) -> tuple[float, float, float]:
    """Mean ||e|| over the period before the change, over the last period, over [30, 40)."""
    e = error_norm(traj)
    n = _period_shift_ticks(cfg)
    before = window(traj, e, CHANGE_S - PERIOD_S, CHANGE_S).mean()
    return before, e[-n:].mean(), window(traj, e, CHANGE_S + 10.0, CHANGE_S + 20.0).mean()


@SLOW
@pytest.mark.xfail(strict=True, reason=(
    'paper C4 not met: after the change the error settles at 1.82x (state feedback) / 1.66x '
    '(output feedback) its pre-change level and stays there; the NN term (~2e-3 Nm) cannot '
    'learn the +65 % gravity load, so only the fixed gains respond'))
@pytest.mark.parametrize('mode', NN_MODES)
def test_mass_change_error_returns_to_its_pre_change_level(mode):
    cfg, traj, _ = paper_run(mode, 'mass_change')
    before, last_period, _ = mass_change_levels(cfg, traj)
    assert last_period <= 1.2 * before, (last_period, before)


# ----------------------------------------------- the learning network (ours, not the paper's)
def learning_run(mode, scenario, **kw):
    return run(mode, scenario, DURATION_S[scenario], network='learning', **kw)


@SLOW
@pytest.mark.parametrize('mode', NN_MODES)
def test_learning_network_brings_the_error_back_after_the_mass_change(mode):
    # What C4 claims and the paper's own network cannot show (xfail above): with our
    # `learning` profile the error over the last period, and over [30, 40) s (10-20 s
    # after the change), is within 1.2x the mean error of the period before the change.
    # Measured (seed 0), mean ||e|| before / last period / [30, 40): output feedback
    # 0.161 / 0.117 / 0.098 mrad, the largest error in [20, 21) 2.3x that of the same
    # phase one period earlier (the change is felt, then learnt); state feedback 0.565 /
    # 0.167 / 0.143 mrad: at K2 = 30 its network is still converging before 20 s, so
    # there the comparison is with a level that is itself still falling.
    cfg, traj, summary = learning_run(mode, 'mass_change')
    assert summary['stable'], summary
    before, last_period, ten_to_twenty = mass_change_levels(cfg, traj)
    assert last_period <= 1.2 * before, (last_period, before)
    assert ten_to_twenty <= 1.2 * before, (ten_to_twenty, before)


@pytest.mark.parametrize('scenario', SCENARIO_CASES)
@pytest.mark.parametrize('mode', NN_MODES)
def test_learning_network_carries_the_load_and_stays_bounded(mode, scenario):
    cfg, traj, summary = learning_run(mode, scenario)
    _, paper_traj, paper_summary = paper_run(mode, scenario)
    after = traj.t_s >= SETTLE_S
    share = (np.abs(traj.nn_torque_nm[after, 0]).mean()
             / np.abs(traj.torque_nm[after, 0]).mean())
    assert share > 0.5, share            # joint 1: the network, not the PD terms, holds it
    norms = traj.weight_norm
    assert np.all(np.isfinite(norms)) and norms.max() <= cfg.controller.nn.weight_bound
    assert summary['stable'], summary
    assert max(summary['rms_error_rad']) < max(paper_summary['rms_error_rad'])


@pytest.mark.parametrize('mode', NN_MODES)
def test_learning_network_with_deployment_gains_holds_1_ms_latency(mode):
    _, _, summary = run(mode, 'circle', 10.0, gains='deployment', latency_ms=1.0,
                        network='learning')
    assert summary['stable'], summary
    assert summary['saturated_ticks'] == 0


@SLOW
def test_model_based_law_that_knows_the_new_masses_shows_no_jump():
    # config: model_based_knows_mass_change = true (law (21) "requires the fully-known
    # system dynamics"), so it switches model at 20 s with the plant.
    _, traj, _ = paper_run('model_based', 'mass_change')
    assert window(traj, error_norm(traj), CHANGE_S, math.inf).max() < 1e-4


# -------------------------------------------------------------------------- C5: step
@pytest.mark.parametrize('mode', PAPER_MODES)
def test_step_reference_is_held_with_a_small_final_error(mode):
    _, traj, summary = paper_run(mode, 'step')
    assert np.all(traj.reference_rad[-1] == AMPLITUDE_RAD)
    final = np.abs(window(traj, traj.position_rad - traj.reference_rad, 9.0, 10.0)).mean(axis=0)
    assert final.max() < RMS_BOUND_RAD, final
    assert summary['stable']


# --------------------------------------------------------------- discretization, latency
def test_forward_euler_observer_diverges_at_1_khz_and_zoh_newest_does_not():
    # 2 s: the summary's torque window starts at 1 s.
    _, traj, summary = run('output_feedback', 'circle', 2.0, discretization='euler',
                           settle_s=1.0)
    assert not summary['stable']
    estimate = traj.velocity_estimate_radps[:100]     # first 0.1 s
    assert not np.all(np.isfinite(estimate)) or np.nanmax(np.abs(estimate)) > 1e6
    _, traj, summary = paper_run('output_feedback', 'circle')
    assert summary['stable']
    assert np.all(np.isfinite(traj.velocity_estimate_radps[1:]))
    assert max(summary['velocity_estimate_rms_error']) < 0.1     # rad/s; measured 0.04


def test_paper_output_feedback_gains_break_with_0_1_ms_latency():
    _, _, summary = run('output_feedback', 'circle', 10.0, latency_ms=0.1)
    assert not summary['stable']
    assert summary['saturated_ticks'] > 1000     # held only by the torque limit


@pytest.mark.parametrize('mode', MODES)
def test_deployment_gains_hold_1_ms_latency(mode):
    _, _, summary = run(mode, 'circle', 10.0, gains='deployment', latency_ms=1.0)
    assert summary['stable'], summary
    assert summary['saturated_ticks'] == 0


def test_paper_state_feedback_gains_hold_0_25_ms_but_not_1_ms():
    _, _, held = run('state_feedback', 'circle', 10.0, latency_ms=0.25)
    _, _, broken = run('state_feedback', 'circle', 10.0, latency_ms=1.0)
    assert held['stable'], held
    assert not broken['stable']


# ---------------------------------------------------------------------------- seeding
NONDETERMINISTIC_KEYS = {'wall_time_s', 'real_time_factor'}


def test_same_seed_gives_identical_runs():
    _, traj_a, a = run('output_feedback', 'circle', 10.0)
    _, traj_b, b = simulate('output_feedback', 'circle', 10.0)
    strip = lambda s: {k: v for k, v in s.items() if k not in NONDETERMINISTIC_KEYS}
    assert strip(a) == strip(b)
    for name, values in traj_a.as_dict().items():
        assert_array_equal(values, getattr(traj_b, name), err_msg=name)


def test_another_seed_changes_the_force_noise_but_not_stability():
    _, traj_a, _ = run('output_feedback', 'circle', 10.0)
    _, traj_b, b = simulate('output_feedback', 'circle', 10.0, seed=1)
    assert not np.array_equal(traj_a.force_n, traj_b.force_n)
    assert b['stable'], b
    assert max(b['rms_error_rad']) < RMS_BOUND_RAD


def test_progress_gets_the_tick_record_of_its_tick():
    cfg = load_config(overrides={'/**': {'run': {'mode': 'output_feedback', 'duration_s': 0.5,
                                                 'settle_s': 0.1}}})
    seen = []
    traj, _ = ClosedLoop(cfg).run(progress=lambda k, n, rec: seen.append((k, n, rec)),
                                  progress_every=100)
    assert [k for k, _, _ in seen] == [100, 200, 300, 400, 500]
    k, n, rec = seen[-1]
    assert n == cfg.ticks and rec.measurement.tick == k - 1
    assert np.array_equal(rec.true_position_rad, traj.position_rad[k - 1])
    assert np.array_equal(rec.result.torque_nm, traj.torque_nm[k - 1])
    assert np.array_equal(rec.result.law.weight_norm, traj.weight_norm[k - 1])
