"""Tier 1: backstepping errors, the three control laws and the Controller wrapper."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from rehab_config.errors import ConfigError
from rehab_config.schema import GainSet, RobustParams, load_config
from rehab_controller.controller import Controller
from rehab_controller.laws import (
    LawOutput,
    ModelBasedLaw,
    OutputFeedbackLaw,
    StateFeedbackLaw,
    backstepping_errors,
    make_law,
    robust_term,
)
from rehab_controller.reference import ReferenceSample
from rehab_plant.dynamics import ARRAYS, FLOATS, TwoLinkArm

DT = 1e-3
SQRT3 = math.sqrt(3.0)
CFG = load_config()
F_BAR = np.array([3.0, 3.4])

# ---- a state with hand-friendly kinematics: q = [pi/6, pi/3] -------------------------
# z1 = q - q_d = [0.05, -0.3];  K1 = diag(10, 20)
# alpha1 = -K1 z1 + q_d' = [-0.5 + 0.2, 6.0 - 0.3] = [-0.3, 5.7]
# z2 = v - alpha1 = [0.5 + 0.3, 1.0 - 5.7] = [0.8, -4.7]
# alpha1' = -K1 (v - q_d') + q_d'' = [-10 (0.3) + 1, -20 (1.3) + 2] = [-2, -24]
Q = np.array([math.pi / 6, math.pi / 3])
V = np.array([0.5, 1.0])
REF = ReferenceSample(Q - np.array([0.05, -0.3]), np.array([0.2, -0.3]), np.array([1.0, 2.0]))
GAINS = GainSet(k1=np.array([10.0, 20.0]), k2=np.array([3.0, 5.0]))
Z1, ALPHA1, Z2, ALPHA1_DOT = [0.05, -0.3], [-0.3, 5.7], [0.8, -4.7], [-2.0, -24.0]
# J(pi/6, pi/3) = [[-(0.35/2 + 0.31), -0.31], [0.35 sqrt3/2, 0]]  (see test_dynamics)
J = np.array([[-0.485, -0.31], [0.35 * SQRT3 / 2, 0.0]])
# J^T f_bar = [-0.485 * 3 + 0.30311 * 3.4, -0.31 * 3] = [-0.42443, -0.93]
JT_FBAR = np.array([-0.485 * 3.0 + 0.35 * SQRT3 / 2 * 3.4, -0.93])

# ---- a state near the origin, where the RBF basis is not negligible -------------------
# K1 = diag(2, 3): z1 = [0.1 - 0.12, -0.2 + 0.15] = [-0.02, -0.05]
# alpha1 = [0.04 + 0.25, 0.15 + 0.05] = [0.29, 0.2];  z2 = [0.3 - 0.29, -0.1 - 0.2]
#        = [0.01, -0.3];  alpha1' = [-2 (0.3 - 0.25) + 0.4, -3 (-0.1 - 0.05) - 0.2] = [0.3, 0.25]
Q_NN, V_NN = np.array([0.1, -0.2]), np.array([0.3, -0.1])
REF_NN = ReferenceSample(np.array([0.12, -0.15]), np.array([0.25, 0.05]),
                         np.array([0.4, -0.2]))
GAINS_NN = GainSet(k1=np.array([2.0, 3.0]), k2=np.array([4.0, 6.0]))
Z_NN = np.array([0.1, -0.2, 0.3, -0.1, 0.29, 0.2, 0.3, 0.25])   # [q, v, alpha1, alpha1']
Z2_NN = np.array([0.01, -0.3])
CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=8)))


def s_direct(z: np.ndarray) -> np.ndarray:
    """S(Z)_k = exp(-||Z - mu_k||^2) with eta^2 = 1, straight from the definition."""
    return np.exp(-np.sum((z - CORNERS) ** 2, axis=1))


def controller_params(**robust):
    return CFG.controller.replace(robust=CFG.controller.robust.replace(**robust))


# -------------------------------------------------------------- backstepping errors
def test_backstepping_errors_hand_values():
    e = backstepping_errors(GAINS.k1, Q, V, REF)
    assert_allclose(e.z1, Z1, atol=1e-14)
    assert_allclose(e.alpha1, ALPHA1, atol=1e-13)
    assert_allclose(e.z2, Z2, atol=1e-13)
    assert_allclose(e.alpha1_dot, ALPHA1_DOT, atol=1e-13)


def test_backstepping_errors_near_origin_hand_values():
    e = backstepping_errors(GAINS_NN.k1, Q_NN, V_NN, REF_NN)
    assert_allclose(np.concatenate((Q_NN, V_NN, e.alpha1, e.alpha1_dot)), Z_NN, atol=1e-14)
    assert_allclose(e.z2, Z2_NN, atol=1e-14)


def test_backstepping_errors_vanish_on_the_reference():
    ref = ReferenceSample(np.array([0.3, -0.1]), np.array([0.5, 0.2]), np.array([0.0, 1.0]))
    e = backstepping_errors(np.array([50.0, 50.0]), ref.position_rad, ref.velocity_radps, ref)
    assert_allclose(e.z1, 0.0, atol=0)
    assert_allclose(e.z2, 0.0, atol=0)
    assert_allclose(e.alpha1, ref.velocity_radps, atol=0)      # alpha1 = q_d'
    assert_allclose(e.alpha1_dot, ref.acceleration_radps2, atol=0)   # alpha1' = q_d''


# ------------------------------------------------------------------- robust term
def robust(term='paper', sign='sign', width=0.01):
    return RobustParams(term=term, sign=sign, boundary_layer_width=width, force_bound_n=F_BAR)


def robust_of(params, jac, z2, ops=FLOATS):
    """robust_term at J (2, 2) and z2 (2,), on floats (or, with ARRAYS, on (1,) arrays)."""
    if ops is ARRAYS:
        jac, z2 = [np.array([x]) for x in np.ravel(jac)], [np.array([x]) for x in z2]
        return np.concatenate(robust_term(ARRAYS, params, *jac, *z2))
    return robust_term(ops, params, *np.ravel(jac).tolist(),
                       *np.asarray(z2, dtype=float).tolist())


def test_paper_robust_term_is_sign_z2_times_jt_fbar():
    # sgn([0.8, -4.7]) (.) [-0.42443, -0.93] = [-0.42443, 0.93]
    assert_allclose(robust_of(robust(), J, Z2), [JT_FBAR[0], 0.93], rtol=1e-12)
    assert_allclose(JT_FBAR, [-0.424430, -0.93], atol=1e-6)


def test_bounded_robust_term_uses_abs_jt():
    # |J^T| f_bar = [0.485 * 3 + 0.30311 * 3.4, 0.31 * 3] = [2.48557, 0.93]
    expected = [0.485 * 3.0 + 0.35 * SQRT3 / 2 * 3.4, -0.93]
    assert_allclose(robust_of(robust('bounded'), J, Z2), expected, rtol=1e-12)
    assert expected[0] == pytest.approx(2.48557, abs=1e-5)


@pytest.mark.parametrize('z2, switch', [([0.004, -4.7], [0.4, -1.0]),
                                        ([-0.0025, 0.02], [-0.25, 1.0]),
                                        ([0.0, 0.01], [0.0, 1.0])])
@pytest.mark.parametrize('ops', [FLOATS, ARRAYS], ids=['floats', 'arrays'])
def test_boundary_layer_uses_clipped_z2_over_width(z2, switch, ops):
    got = robust_of(robust(sign='boundary_layer', width=0.01), J, z2, ops)
    assert_allclose(got, np.array(switch) * JT_FBAR, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('ops', [FLOATS, ARRAYS], ids=['floats', 'arrays'])
def test_robust_term_none_and_zero_z2(ops):
    assert_array_equal(robust_of(robust('none'), J, Z2, ops), np.zeros(2))
    assert_array_equal(robust_of(robust(), J, np.zeros(2), ops), np.zeros(2))   # sgn(0) = 0
    # the sign of z2 on floats and on arrays
    assert_array_equal(robust_of(robust(), J, Z2, ops), robust_of(robust(), J, Z2, ARRAYS))


# -------------------------------------------------------------- model-based (21)
def test_model_based_torque_is_equation_21_with_the_nominal_model():
    arm = TwoLinkArm(CFG.robot)
    f = np.array([1.2, 2.6])
    out = ModelBasedLaw(GAINS, CFG.robot).update(0.0, Q, V, REF, f, DT)
    # tau = -z1 - K2 z2 + J^T f + C(q, v) alpha1 + G + M alpha1'
    # -z1 - K2 z2 = [-0.05 - 3 * 0.8, 0.3 + 5 * 4.7] = [-2.45, 23.8]
    a1 = np.array(ALPHA1)
    expected = (np.array([-2.45, 23.8]) + arm.jacobian(Q).T @ f
                + arm.coriolis_matrix(Q, V) @ a1 + arm.gravity(Q)
                + arm.mass_matrix(Q) @ np.array(ALPHA1_DOT))
    assert_allclose(out.torque_nm, expected, rtol=1e-12)
    assert_array_equal(out.nn_torque_nm, np.zeros(2))
    assert_array_equal(out.robust_torque_nm, np.zeros(2))


def test_model_based_torque_fully_by_hand():
    # Same state, f = 0, with the Table 1 closed forms of test_dynamics:
    # M = [[0.31358, 0.06389875], [0.06389875, 0.0408425]], h = a2 sin q2 = 0.0399346
    # C = [[-h v2, -h (v1 + v2)], [h v1, 0]] = [[-h, -1.5 h], [0.5 h, 0]]
    # C alpha1 = [0.3 h - 8.55 h, -0.15 h] = [-8.25 h, -0.15 h];  G = [5.500972, 0]
    # M alpha1' = [-2 * 0.31358 - 24 * 0.06389875, -2 * 0.06389875 - 24 * 0.0408425]
    #           = [-2.16073, -1.1080175]
    h = 0.0461125 * SQRT3 / 2
    expected = np.array([-2.45 - 8.25 * h + 6.351975 * SQRT3 / 2 - 2.16073,
                         23.8 - 0.15 * h - 1.1080175])
    out = ModelBasedLaw(GAINS, CFG.robot).update(0.0, Q, V, REF, np.zeros(2), DT)
    assert_allclose(out.torque_nm, expected, rtol=1e-12)
    assert_allclose(expected, [0.560781, 22.685992], atol=1e-6)


def test_make_law_model_based_knows_the_mass_change_when_configured():
    cfg = load_config(overrides={'/**': {'run': {'scenario': 'mass_change',
                                                 'mode': 'model_based'}}})
    changed = TwoLinkArm(cfg.robot.with_masses(np.array([3.0, 1.5])))
    law = ModelBasedLaw.from_config(cfg)
    law.k21, law.k22 = GAINS.k2      # the hand values' K2 (K1 of model_based is 10, 10)
    law.k11, law.k12 = GAINS.k1
    f = np.zeros(2)
    before = law.update(19.999, Q, V, REF, f, DT).torque_nm
    after = law.update(20.0, Q, V, REF, f, DT).torque_nm
    expected_after = (np.array([-2.45, 23.8]) + changed.coriolis_matrix(Q, V) @ ALPHA1
                      + changed.gravity(Q) + changed.mass_matrix(Q) @ ALPHA1_DOT)
    assert_allclose(after, expected_after, rtol=1e-12)
    assert not np.allclose(before, after)


def test_make_law_model_based_keeps_table1_when_not_told():
    cfg = load_config(overrides={
        '/**': {'run': {'scenario': 'mass_change', 'mode': 'model_based'}},
        'controller': {'model_based_knows_mass_change': False}})
    law = make_law(cfg)
    f = np.zeros(2)
    assert_array_equal(law.update(0.0, Q, V, REF, f, DT).torque_nm,
                       law.update(25.0, Q, V, REF, f, DT).torque_nm)


# -------------------------------------------------------- state feedback (23)+(25)
def test_state_feedback_first_tick_with_zero_weights():
    law = StateFeedbackLaw(GAINS, CFG.controller, CFG.robot.link_length_m)
    out = law.update(0.0, Q, V, REF, None, DT)
    # robust = -sgn(z2) (.) J^T f_bar = -[-0.42443, 0.93] = [0.42443, -0.93]
    # tau = [-2.45, 23.8] + [0.42443, -0.93] = [-2.02557, 22.87]
    assert_allclose(out.robust_torque_nm, [-JT_FBAR[0], -0.93], rtol=1e-12)
    assert_allclose(out.torque_nm, [-2.45 - JT_FBAR[0], 23.8 - 0.93], rtol=1e-12)
    assert_allclose(out.torque_nm, [-2.02557, 22.87], atol=1e-5)
    assert_array_equal(out.nn_torque_nm, np.zeros(2))
    assert_allclose(out.errors.z2, Z2, atol=1e-13)


def test_state_feedback_bounded_variant_uses_abs_jt():
    law = StateFeedbackLaw(GAINS, controller_params(term='bounded'), CFG.robot.link_length_m)
    out = law.update(0.0, Q, V, REF, None, DT)
    # robust = -[2.48557, -0.93];  tau = [-2.45 - 2.48557, 23.8 + 0.93] = [-4.93557, 24.73]
    abs_jt_fbar0 = 0.485 * 3.0 + 0.35 * SQRT3 / 2 * 3.4
    assert_allclose(out.torque_nm, [-2.45 - abs_jt_fbar0, 23.8 + 0.93], rtol=1e-12)


def test_state_feedback_boundary_layer_variant():
    # Make z2_1 = 0.004 inside the 0.01 layer: v1 = alpha1_1 + 0.004 = -0.296
    v = np.array([-0.296, 1.0])
    law = StateFeedbackLaw(GAINS, controller_params(sign='boundary_layer'),
                           CFG.robot.link_length_m)
    out = law.update(0.0, Q, v, REF, None, DT)
    # -z1 - K2 z2 = [-0.05 - 3 * 0.004, 23.8];  robust = -[0.4, -1] (.) J^T f_bar
    expected = [-0.05 - 0.012 - 0.4 * JT_FBAR[0], 23.8 - 0.93]
    assert_allclose(out.torque_nm, expected, rtol=1e-10)


def test_state_feedback_weights_after_one_and_two_ticks():
    params = CFG.controller                 # gamma = 10, sigma = 0.02, eta^2 = 1
    law = StateFeedbackLaw(GAINS_NN, params, CFG.robot.link_length_m)
    s1 = s_direct(Z_NN)
    out1 = law.update(0.0, Q_NN, V_NN, REF_NN, None, DT)
    assert_array_equal(out1.nn_torque_nm, np.zeros(2))      # W(0) = 0
    # W_i(1) = (1 - dt gamma sigma) * 0 - dt gamma S z2_i = -0.01 S z2_i
    # -> column 0 = -0.01 * 0.01 S = -1e-4 S, column 1 = -0.01 * (-0.3) S = 3e-3 S
    assert law.weights.shape == (256, 2)
    assert_allclose(law.weights[:, 0], -1e-4 * s1, rtol=1e-10)
    assert_allclose(law.weights[:, 1], 3e-3 * s1, rtol=1e-10)
    assert_allclose(out1.weight_norm, [1e-4 * np.linalg.norm(s1), 3e-3 * np.linalg.norm(s1)],
                    rtol=1e-10)
    assert np.min(s1) > 1e-8                 # the basis is not negligible here

    # second tick at another velocity: NN term = W(1)^T S(Z(2))
    v2 = np.array([0.1, 0.2])
    e2 = backstepping_errors(GAINS_NN.k1, Q_NN, v2, REF_NN)
    # alpha1 unchanged [0.29, 0.2]; alpha1' = [-2 (0.1 - 0.25) + 0.4, -3 (0.2 - 0.05) - 0.2]
    #                                       = [0.7, -0.65];  z2 = [0.1 - 0.29, 0.2 - 0.2]
    assert_allclose(e2.alpha1_dot, [0.7, -0.65], atol=1e-14)
    assert_allclose(e2.z2, [-0.19, 0.0], atol=1e-14)
    s2 = s_direct(np.array([0.1, -0.2, 0.1, 0.2, 0.29, 0.2, 0.7, -0.65]))
    w1 = np.column_stack([-1e-4 * s1, 3e-3 * s1])
    out2 = law.update(DT, Q_NN, v2, REF_NN, None, DT)
    assert_allclose(out2.nn_torque_nm, w1.T @ s2, rtol=1e-10)
    # W(2) = (1 - 1e-3 * 10 * 0.02) W(1) - 0.01 S2 z2 = 0.9998 W(1) - 0.01 S2 [-0.19, 0]
    w2 = 0.9998 * w1 - 0.01 * np.outer(s2, [-0.19, 0.0])
    assert_allclose(law.weights, w2, rtol=1e-10)


def test_sigma_modification_decays_weights_when_z2_is_zero():
    law = StateFeedbackLaw(GAINS_NN, CFG.controller, CFG.robot.link_length_m)
    law.weight_rows[:] = 1.0
    ref = ReferenceSample(Q_NN, V_NN, np.zeros(2))          # on the reference: z2 = 0
    law.update(0.0, Q_NN, V_NN, ref, None, DT)
    assert_allclose(law.weights, 0.9998, rtol=1e-14)        # 1 - dt gamma sigma


# ------------------------------------------------------- output feedback (42)+(43)
def test_output_feedback_has_no_robust_term():
    law = OutputFeedbackLaw(GAINS, CFG.controller, CFG.robot.link_length_m)
    out = law.update(0.0, Q, V, REF, None, DT)
    assert_array_equal(out.robust_torque_nm, np.zeros(2))
    assert_allclose(out.torque_nm, [-2.45, 23.8], rtol=1e-12)   # -z1 - K2 z2 only
    assert OutputFeedbackLaw.uses_velocity_estimate and not OutputFeedbackLaw.uses_force


def test_output_feedback_adapts_like_state_feedback():
    of = OutputFeedbackLaw(GAINS_NN, CFG.controller, CFG.robot.link_length_m)
    sf = StateFeedbackLaw(GAINS_NN, CFG.controller, CFG.robot.link_length_m)
    of.update(0.0, Q_NN, V_NN, REF_NN, None, DT)
    sf.update(0.0, Q_NN, V_NN, REF_NN, None, DT)
    assert_array_equal(of.weights, sf.weights)


def test_make_law_picks_the_class_of_the_laws_table_and_rejects_unknown_modes():
    for mode, cls in (('model_based', ModelBasedLaw), ('state_feedback', StateFeedbackLaw),
                      ('output_feedback', OutputFeedbackLaw)):
        cfg = load_config(overrides={'/**': {'run': {'mode': mode}}})
        assert type(make_law(cfg)) is cls
    with pytest.raises(ConfigError, match="run.mode: expected .* got 'lqr'"):
        load_config(overrides={'/**': {'run': {'mode': 'lqr'}}})


# -------------------------------------------------------------------- Controller
class FixedLaw:
    """A stand-in law that returns preset torques, one per call."""

    def __init__(self, torques):
        self.torques = [np.array(t, dtype=float) for t in torques]
        self.calls = 0

    def update(self, t_s, position_rad, velocity_radps, ref, force_n, dt_s):
        torque = tuple(self.torques[self.calls].tolist())
        self.calls += 1
        zero = (0.0, 0.0)
        return LawOutput(torque, None, zero, zero, zero)


def test_controller_clips_at_the_limit_and_counts_saturated_ticks():
    law = FixedLaw([[60.0, -10.0], [10.0, 10.0], [-70.0, 80.0], [50.0, -50.0]])
    ctl = Controller(law, np.array([50.0, 50.0]))
    results = [ctl.step(0.0, Q, V, REF, None, DT) for _ in range(4)]
    assert_array_equal(results[0].torque_nm, [50.0, -10.0])
    assert_array_equal(results[1].torque_nm, [10.0, 10.0])
    assert_array_equal(results[2].torque_nm, [-50.0, 50.0])
    assert_array_equal(results[3].torque_nm, [50.0, -50.0])     # exactly at the limit
    assert [r.saturated for r in results] == [True, False, True, False]
    assert ctl.saturated_ticks == 2
    # plain Python types (a numpy bool would make the count an np.int64, which the
    # nodes' JSON statistics would write as 2.0)
    assert all(type(r.saturated) is bool for r in results)
    assert type(ctl.saturated_ticks) is int
    assert ctl.faulted_ticks == 0
    assert_array_equal(results[0].law.torque_nm, [60.0, -10.0])   # unsaturated kept


def test_controller_per_joint_limits():
    ctl = Controller(FixedLaw([[3.0, -3.0]]), np.array([5.0, 2.0]))
    assert_array_equal(ctl.step(0.0, Q, V, REF, None, DT).torque_nm, [3.0, -2.0])


@pytest.mark.parametrize('bad', ['position', 'velocity', 'force'])
def test_controller_non_finite_input_gives_zero_torque_and_keeps_the_weights(bad):
    law = StateFeedbackLaw(GAINS_NN, CFG.controller, CFG.robot.link_length_m)
    ctl = Controller(law, CFG.safety.torque_limit_nm)
    ctl.step(0.0, Q_NN, V_NN, REF_NN, None, DT)                  # non-zero weights
    weights = law.weights.copy()
    q, v, f = Q_NN.copy(), V_NN.copy(), np.array([1.0, 2.0])
    {'position': q, 'velocity': v, 'force': f}[bad][1] = np.nan
    result = ctl.step(DT, q, v, REF_NN, f, DT)
    assert_array_equal(result.torque_nm, np.zeros(2))
    assert (result.fault, result.law, bool(result.saturated)) == ('non-finite input', None,
                                                                   False)
    assert ctl.faulted_ticks == 1
    assert_array_equal(law.weights, weights)


def test_controller_non_finite_law_output_skips_the_adaptation():
    law = StateFeedbackLaw(GAINS_NN, CFG.controller, CFG.robot.link_length_m)
    ctl = Controller(law, CFG.safety.torque_limit_nm)
    ctl.step(0.0, Q_NN, V_NN, REF_NN, None, DT)
    weights = law.weights.copy()
    bad_ref = ReferenceSample(np.array([np.inf, 0.0]), REF_NN.velocity_radps,
                              REF_NN.acceleration_radps2)
    with np.errstate(invalid='ignore'):        # inf - inf inside the RBF exponent
        result = ctl.step(DT, Q_NN, V_NN, bad_ref, None, DT)
    assert_array_equal(result.torque_nm, np.zeros(2))
    assert result.fault == 'non-finite torque'
    assert ctl.faulted_ticks == 1
    assert_array_equal(law.weights, weights)
    # and the next good tick proceeds normally
    assert ctl.step(2 * DT, Q_NN, V_NN, REF_NN, None, DT).fault is None


# ------------------------------------------------------- weight bound (projection)
def test_projection_scales_the_weights_back_onto_the_bound():
    # every weight 1 with sigma-decay 1 - dt gamma sigma and z2 = 0 (on the reference):
    # ||W_i|| = sqrt(l) * 0.9998 > bound = 2, so the row is scaled to norm 2 exactly
    nn = CFG.controller.nn.replace(weight_bound=2.0)
    law = StateFeedbackLaw(GAINS_NN, CFG.controller.replace(nn=nn), CFG.robot.link_length_m)
    law.weight_rows[:] = 1.0
    ref = ReferenceSample(Q_NN, V_NN, np.zeros(2))
    out = law.update(0.0, Q_NN, V_NN, ref, None, DT)
    assert_allclose(out.weight_norm, [2.0, 2.0], rtol=1e-14)
    assert_allclose(law.weight_rows, 2.0 / 16.0, rtol=1e-14)   # sqrt(256) = 16
    # below the bound nothing is projected
    law.weight_rows[:] = 0.1
    out = law.update(0.0, Q_NN, V_NN, ref, None, DT)
    assert_allclose(law.weight_rows, 0.1 * 0.9998, rtol=1e-14)


def test_learning_profile_builds_its_grid_network():
    cfg = load_config(overrides={'/**': {'run': {'network': 'learning'}}})
    law = OutputFeedbackLaw(GAINS_NN, cfg.controller, cfg.robot.link_length_m)
    assert law.network.size == 49 and law.weight_rows.shape == (2, 49)
    assert law.weight_bound == cfg.controller.nn.weight_bound
