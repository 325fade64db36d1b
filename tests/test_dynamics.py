"""Tier 1: the 2-link arm's M, C, G, J against hand-derived Table 1 numbers, Property 2,
the fast-path acceleration, and the RK4 integrator.

Table 1 with l_ci = l_i / 2, I_i = m_i l_i^2 / 4, g = 9.81:

    m1 = 2.0, m2 = 0.85, l1 = 0.35, l2 = 0.31  ->  lc1 = 0.175, lc2 = 0.155
    I1 = 2 * 0.35^2 / 4 = 0.06125,   I2 = 0.85 * 0.31^2 / 4 = 0.02042125
    a1 = m1 lc1^2 + m2 (l1^2 + lc2^2) + I1 + I2
       = 0.06125 + 0.85 * 0.146525 + 0.06125 + 0.02042125 = 0.2674675
    a2 = m2 l1 lc2 = 0.85 * 0.35 * 0.155 = 0.0461125
    a3 = m2 lc2^2 + I2 = 0.02042125 + 0.02042125 = 0.0408425
    g1 = (m1 lc1 + m2 l1) g = (0.35 + 0.2975) * 9.81 = 6.351975      (l_c1, not l_c2)
    g2 = m2 lc2 g = 0.13175 * 9.81 = 1.2924675
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rehab_config.schema import load_config
from rehab_plant.dynamics import TwoLinkArm

A1, A2, A3 = 0.2674675, 0.0461125, 0.0408425
G1, G2 = 6.351975, 1.2924675
L1, L2 = 0.35, 0.31
SQRT3 = math.sqrt(3.0)


@pytest.fixture(scope='module')
def arm() -> TwoLinkArm:
    return TwoLinkArm(load_config().robot)


def random_states(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3.0, 3.0, 2),
               rng.uniform(-10.0, 10.0, 2), rng.uniform(-5.0, 5.0, 2))


# --------------------------------------------------------------------- parameters
def test_table1_derived_com_length_and_inertia():
    robot = load_config().robot
    assert_allclose(robot.com_length_m, [0.175, 0.155], rtol=1e-15)
    # I_i = m_i l_i^2 / 4: 2 * 0.1225 / 4 = 0.06125,  0.85 * 0.0961 / 4 = 0.02042125
    assert_allclose(robot.inertia_kgm2, [0.06125, 0.02042125], rtol=1e-14)


# --------------------------------------------------------------------- q = [0, 0]
def test_matrices_at_zero_configuration(arm):
    q, dq = np.zeros(2), np.array([1.5, -0.7])
    # cos q2 = 1: M11 = a1 + 2 a2 = 0.3596925, M12 = a3 + a2 = 0.086955, M22 = a3
    assert_allclose(arm.mass_matrix(q), [[0.3596925, 0.086955], [0.086955, 0.0408425]],
                    rtol=1e-13)
    # sin q2 = 0 -> every Coriolis entry vanishes, whatever dq is
    assert_allclose(arm.coriolis_matrix(q, dq), np.zeros((2, 2)), atol=1e-15)
    # cos q1 = cos(q1 + q2) = 1: G = [g1 + g2, g2] = [7.6444425, 1.2924675]
    assert_allclose(arm.gravity(q), [7.6444425, 1.2924675], rtol=1e-13)
    # sines 0, cosines 1: J = [[0, 0], [l1 + l2, l2]] = [[0, 0], [0.66, 0.31]]
    assert_allclose(arm.jacobian(q), [[0.0, 0.0], [0.66, 0.31]], atol=1e-15)


def test_link1_gravity_uses_lc1_not_the_printed_lc2(arm):
    # Printed (66): (m1 lc2 + m2 l1) g + m2 lc2 g = (0.31 + 0.2975) 9.81 + 1.2924675
    #             = 7.2520425.  Potential energy (64) gives l_c1: 7.6444425.
    g1_q0 = arm.gravity(np.zeros(2))[0]
    assert g1_q0 == pytest.approx(7.6444425, rel=1e-13)
    assert g1_q0 != pytest.approx(7.2520425, rel=1e-3)


# --------------------------------------------------------------- q = [pi/6, pi/3]
def test_matrices_at_pi6_pi3(arm):
    q, dq = np.array([math.pi / 6, math.pi / 3]), np.array([1.0, -2.0])
    # cos q2 = 1/2: M11 = a1 + a2 = 0.31358, M12 = a3 + a2/2 = 0.06389875, M22 = a3
    assert_allclose(arm.mass_matrix(q), [[0.31358, 0.06389875], [0.06389875, 0.0408425]],
                    rtol=1e-13)
    # h = a2 sin q2 = 0.0461125 * sqrt(3)/2 = 0.0399346;  dq = [1, -2]:
    # C = [[-h dq2, -h (dq1 + dq2)], [h dq1, 0]] = [[2h, h], [h, 0]]
    h = 0.0461125 * SQRT3 / 2
    assert_allclose(arm.coriolis_matrix(q, dq), [[2 * h, h], [h, 0.0]], rtol=1e-13)
    # q1 + q2 = pi/2, cos = 0: G = [g1 cos(pi/6), 0] = [6.351975 sqrt(3)/2, 0] = [5.50097, 0]
    assert_allclose(arm.gravity(q), [6.351975 * SQRT3 / 2, 0.0], rtol=1e-13, atol=1e-15)
    # sin(q1 + q2) = 1, cos(q1 + q2) = 0, sin q1 = 1/2, cos q1 = sqrt(3)/2:
    # J = [[-(0.35/2 + 0.31), -0.31], [0.35 sqrt(3)/2, 0]] = [[-0.485, -0.31], [0.30311, 0]]
    assert_allclose(arm.jacobian(q), [[-0.485, -0.31], [0.35 * SQRT3 / 2, 0.0]],
                    rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize('q2', np.linspace(-np.pi, np.pi, 13))
def test_mass_matrix_symmetric_positive_definite(arm, q2):
    m = arm.mass_matrix(np.array([0.3, q2]))
    assert_allclose(m, m.T, rtol=0, atol=0)
    # det = (a1 + 2 a2 c)(a3) - (a3 + a2 c)^2 >= a1 a3 - a3^2 - a2^2 = 0.00710 > 0 for all c
    assert np.all(np.linalg.eigvalsh(m) > 0.0)
    assert np.linalg.det(m) >= A1 * A3 - A3 ** 2 - A2 ** 2 - 1e-15


def test_jacobian_is_derivative_of_end_point_kinematics(arm):
    # phi(q) = [l1 c1 + l2 c12, l1 s1 + l2 s12] (69); J = d phi / dq by central differences
    def phi(q):
        return np.array([L1 * math.cos(q[0]) + L2 * math.cos(q[0] + q[1]),
                         L1 * math.sin(q[0]) + L2 * math.sin(q[0] + q[1])])
    q, h = np.array([0.4, -1.1]), 1e-6
    numeric = np.column_stack([(phi(q + h * e) - phi(q - h * e)) / (2 * h) for e in np.eye(2)])
    assert_allclose(arm.jacobian(q), numeric, atol=1e-9)


# --------------------------------------------------------------------- Property 2
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_mdot_minus_2c_is_skew_symmetric(arm, seed):
    for q, dq, _, _ in random_states(5, seed):
        # Mdot along the trajectory q + dq h, by central differences (error O(h^2))
        h = 1e-6
        mdot_fd = (arm.mass_matrix(q + dq * h) - arm.mass_matrix(q - dq * h)) / (2 * h)
        mdot = arm.mass_matrix_derivative(q, dq)
        assert_allclose(mdot, mdot_fd, atol=1e-8)
        c = arm.coriolis_matrix(q, dq)
        for n in (mdot_fd - 2 * c, mdot - 2 * c):
            assert_allclose(n + n.T, np.zeros((2, 2)), atol=1e-8)
            # x^T (Mdot - 2C) x = 0 for any x
            x = np.array([0.7, -1.3])
            assert abs(x @ n @ x) < 1e-8


def test_mass_matrix_derivative_closed_form(arm):
    # dM11/dt = -2 a2 sin q2 dq2,  dM12/dt = -a2 sin q2 dq2,  dM22/dt = 0
    # q2 = pi/2, dq2 = 2: d = -0.0461125 * 1 * 2 = -0.092225
    mdot = arm.mass_matrix_derivative(np.array([0.0, math.pi / 2]), np.array([5.0, 2.0]))
    assert_allclose(mdot, [[-0.18445, -0.092225], [-0.092225, 0.0]], rtol=1e-13)


# ------------------------------------------------------------------ acceleration
def test_acceleration_matches_matrix_form(arm):
    for q, dq, tau, f in random_states(20, seed=7):
        # q'' = M^-1 (tau - J^T f - C dq - G), built from the matrix functions
        rhs = (tau - arm.jacobian(q).T @ f - arm.coriolis_matrix(q, dq) @ dq
               - arm.gravity(q))
        expected = np.linalg.solve(arm.mass_matrix(q), rhs)
        got = arm.acceleration(*q, *dq, *tau, *f)
        assert_allclose(got, expected, rtol=1e-11, atol=1e-11)


def test_acceleration_at_rest_in_zero_configuration_hand_value(arm):
    # q = dq = 0, tau = f = 0: q'' = -M^-1 G with M = [[0.3596925, 0.086955], [., 0.0408425]],
    # G = [7.6444425, 1.2924675]; det = 0.3596925 * 0.0408425 - 0.086955^2 = 0.00712951
    # q1'' = -(0.0408425 * 7.6444425 - 0.086955 * 1.2924675) / det = -28.0286
    # q2'' = -(0.3596925 * 1.2924675 - 0.086955 * 7.6444425) / det = +28.0286
    det = 0.3596925 * 0.0408425 - 0.086955 ** 2
    expected = (-(0.0408425 * 7.6444425 - 0.086955 * 1.2924675) / det,
                -(0.3596925 * 1.2924675 - 0.086955 * 7.6444425) / det)
    assert_allclose(arm.acceleration(0, 0, 0, 0, 0, 0, 0, 0), expected, rtol=1e-12)
    assert_allclose(expected, (-28.0286, 28.0286), atol=1e-4)


# --------------------------------------------------------------------------- RK4
def _rk4_one_vs_fine(arm, state, forcing):
    one = np.array(arm.rk4_step(state, 1e-3, *forcing))
    fine = state
    for _ in range(100):
        fine = arm.rk4_step(fine, 1e-5, *forcing)
    return one, np.array(fine)


@pytest.mark.parametrize('seed', [11, 12, 13])
def test_rk4_step_agrees_with_100_finer_steps_in_the_operating_envelope(arm, seed):
    # Envelope of the paper's runs: |dq| <= 1 rad/s, |tau| <= 5 N m, |f| <= f_bar.
    # The 1 ms step's error vs 100 x 10 us steps is ~2e-10 at worst here.
    rng = np.random.default_rng(seed)
    for _ in range(5):
        state = (*rng.uniform(-np.pi, np.pi, 2), *rng.uniform(-1.0, 1.0, 2))
        forcing = (*rng.uniform(-5.0, 5.0, 2), *rng.uniform(-3.4, 3.4, 2))
        one, fine = _rk4_one_vs_fine(arm, state, forcing)
        assert_allclose(one, fine, rtol=0, atol=5e-10)


def test_rk4_step_at_the_torque_limit_is_still_accurate_relative_to_the_tick(arm):
    # At |tau| = 50 N m on the light link 2 (M22 = 0.041) q2'' reaches ~1e3 rad/s^2;
    # the absolute error grows (~1e-7) but stays < 1e-6 of the tick's own increment.
    rng = np.random.default_rng(5)
    for _ in range(5):
        state = (*rng.uniform(-np.pi, np.pi, 2), *rng.uniform(-5.0, 5.0, 2))
        forcing = (*rng.choice([-50.0, 50.0], 2), *rng.uniform(-3.4, 3.4, 2))
        one, fine = _rk4_one_vs_fine(arm, state, forcing)
        increment = np.max(np.abs(fine - np.array(state)))
        assert np.max(np.abs(one - fine)) < 1e-6 * increment


def test_rk4_step_is_fourth_order(arm):
    # Halving h divides the one-step error by ~2^5 = 32 (local error O(h^5)).
    state, forcing = (0.3, -0.8, 2.0, -1.5), (1.0, -0.5, 2.0, 1.0)

    def reference(h):
        s = state
        for _ in range(200):
            s = arm.rk4_step(s, h / 200, *forcing)
        return np.array(s)

    errors = [np.max(np.abs(np.array(arm.rk4_step(state, h, *forcing)) - reference(h)))
              for h in (2e-2, 1e-2)]
    assert 20.0 < errors[0] / errors[1] < 45.0


def test_gravity_compensation_keeps_the_arm_at_rest(arm):
    q0 = np.array([0.4, -0.9])
    tau = arm.gravity(q0)           # tau = G(q0), f = 0, dq = 0 -> q'' = M^-1 (G - G) = 0
    state = (*q0, 0.0, 0.0)
    for _ in range(1000):           # 1 s at 1 ms
        state = arm.rk4_step(state, 1e-3, *tau, 0.0, 0.0)
    assert_allclose(state, (*q0, 0.0, 0.0), atol=1e-12)


def test_unforced_arm_conserves_energy(arm):
    # E = 1/2 dq^T M dq + P,  P = g1 sin q1 + g2 sin(q1 + q2)  (so dP/dq = G);
    # with tau = 0, f = 0 (no damping) E is constant; RK4 drift over 1 s is tiny.
    def energy(s):
        q, dq = np.array(s[:2]), np.array(s[2:])
        return 0.5 * dq @ arm.mass_matrix(q) @ dq + G1 * math.sin(q[0]) + G2 * math.sin(
            q[0] + q[1])
    state = (0.0, 0.0, 0.0, 0.0)     # released horizontally: falls and swings
    e0 = energy(state)
    for _ in range(1000):
        state = arm.rk4_step(state, 1e-3, 0.0, 0.0, 0.0, 0.0)
    assert abs(state[0]) > 0.1       # it really moved
    assert abs(energy(state) - e0) < 1e-6 * (G1 + G2)
