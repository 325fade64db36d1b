"""Tier 1: the high-gain observer (40)-(41) against its analytic ramp and step responses.

Per joint, pi' = A pi + B x1 with A = [[0, 1/eps], [-1/eps, -lam/eps]], B = [0, 1/eps].
Characteristic polynomial s^2 + (lam/eps) s + 1/eps^2, so s = (-lam +- sqrt(lam^2 - 4))/(2 eps):
lam = 4 -> s = (-2 +- sqrt 3)/eps = -267.95, -3732.05 rad/s;  lam = 2 -> s = -1/eps (double).

e^{At} is written out by hand below (Sylvester / Cayley-Hamilton), never with expm.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rehab_config.schema import load_config
from rehab_observer.high_gain import HighGainObserver, discretize, observer_matrices

EPS = 1e-3
DT = 1e-3
LAMBDA = (4.0, 2.0)        # joint 1 (distinct roots), joint 2 (double root)


def hand_a(lam: float) -> np.ndarray:
    return np.array([[0.0, 1.0 / EPS], [-1.0 / EPS, -lam / EPS]])


def hand_expm(lam: float, t: float) -> np.ndarray:
    """e^{At} for one joint, by the spectral formulas."""
    a, eye = hand_a(lam), np.eye(2)
    if lam == 2.0:
        s = -1.0 / EPS          # double root: (A - sI)^2 = 0, so e^{At} = e^{st}(I + (A - sI)t)
        return math.exp(s * t) * (eye + (a - s * eye) * t)
    root = math.sqrt(lam * lam - 4.0)
    s1, s2 = (-lam + root) / (2 * EPS), (-lam - root) / (2 * EPS)
    return (math.exp(s1 * t) * (a - s2 * eye) - math.exp(s2 * t) * (a - s1 * eye)) / (s1 - s2)


def ramp_response(lam: float, slope: float, t: float) -> np.ndarray:
    """pi(t) for x1 = slope * t, pi(0) = 0.

    Particular solution pi_p = [a t - lam eps a, eps a]: pi_1' = a = pi_2/eps and
    eps pi_2' = 0 = -lam eps a - (a t - lam eps a) + a t.  Homogeneous part e^{At} e0,
    e0 = -pi_p(0) = [lam eps a, -eps a].
    """
    particular = np.array([slope * t - lam * EPS * slope, EPS * slope])
    e0 = np.array([lam * EPS * slope, -EPS * slope])
    return particular + hand_expm(lam, t) @ e0


def step_response(lam: float, level: float, t: float) -> np.ndarray:
    """pi(t) for x1 = c (t >= 0), pi(0) = 0: pi_p = [c, 0], e0 = [-c, 0]."""
    return np.array([level, 0.0]) + hand_expm(lam, t) @ np.array([-level, 0.0])


def make_observer(discretization: str, lambda1=LAMBDA) -> HighGainObserver:
    cfg = load_config(overrides={'observer': {'discretization': discretization,
                                              'epsilon': EPS, 'lambda1': list(lambda1)}})
    return HighGainObserver(cfg.observer, DT)


def run(observer: HighGainObserver, samples: np.ndarray) -> np.ndarray:
    """Feed (N, 2) samples; return pi after each one, (N, 2 joints, 2)."""
    out = []
    for x in samples:
        observer.update(x)
        out.append(observer.pi.copy())
    return np.array(out)


# ------------------------------------------------------------------- the helpers
@pytest.mark.parametrize('lam', LAMBDA)
def test_hand_expm_is_the_matrix_exponential(lam):
    # d/dt e^{At} = A e^{At}, e^{A0} = I, and the semigroup law e^{A(t+u)} = e^{At}e^{Au}
    t, h = 2.3e-3, 1e-9
    assert_allclose(hand_expm(lam, 0.0), np.eye(2), atol=1e-15)
    deriv = (hand_expm(lam, t + h) - hand_expm(lam, t - h)) / (2 * h)
    assert_allclose(deriv, hand_a(lam) @ hand_expm(lam, t), rtol=1e-5, atol=1e-3)
    assert_allclose(hand_expm(lam, 3e-3), hand_expm(lam, 1e-3) @ hand_expm(lam, 2e-3),
                    rtol=1e-12, atol=1e-15)


def test_observer_matrices_match_equations_40_41():
    a, b = observer_matrices(EPS, 4.0)
    assert_allclose(a, [[0.0, 1000.0], [-1000.0, -4000.0]])
    assert_allclose(b, [0.0, 1000.0])


@pytest.mark.parametrize('lam', LAMBDA)
def test_zoh_phi_and_gamma1_equal_the_hand_exponential(lam):
    phi, gamma1, gamma2 = discretize(*observer_matrices(EPS, lam), DT, 'zoh_previous')
    hand_phi = hand_expm(lam, DT)
    assert_allclose(phi, hand_phi, rtol=1e-12, atol=1e-14)
    # Gamma1 = A^-1 (Phi - I) B with A^-1 = [[-lam eps, -eps], [eps, 0]], B = [0, 1/eps]:
    # Gamma1 = [1 - Phi22 - lam Phi12, Phi12]
    assert_allclose(gamma1, [1.0 - hand_phi[1, 1] - lam * hand_phi[0, 1], hand_phi[0, 1]],
                    rtol=1e-11, atol=1e-14)
    assert_allclose(gamma2, np.zeros(2), atol=0)


# --------------------------------------------------------- FOH: exact for a ramp
@pytest.mark.parametrize('slope', [1.0, -0.37])
def test_foh_samples_equal_the_analytic_ramp_response(slope):
    n = 60
    t = np.arange(n) * DT
    samples = np.column_stack([slope * t, slope * t])
    got = run(make_observer('foh'), samples)
    for j, lam in enumerate(LAMBDA):
        expected = np.array([ramp_response(lam, slope, tk) for tk in t])
        # relative to each component's scale: pi_1 ~ a t_end, pi_2 ~ eps a
        scale = np.array([abs(slope) * t[-1], EPS * abs(slope)])
        assert_allclose(got[:, j, :] / scale, expected / scale, rtol=0, atol=1e-9)


def test_foh_ramp_velocity_estimate_converges_to_the_slope():
    slope = 0.8
    obs = make_observer('foh')
    for k in range(21):                     # t_20 = 20 ms
        v = obs.update(np.full(2, slope * k * DT))
    # slowest mode exp(-267.95 * 0.02) = 4.7e-3 (joint 1); joint 2's exp(-20) is gone
    assert_allclose(v, [slope, slope], rtol=1e-2)
    # and the hand formula's x2_hat = pi_2 / eps at 20 ms agrees
    assert v[0] == pytest.approx(ramp_response(4.0, slope, 0.02)[1] / EPS, rel=1e-9)
    for k in range(21, 101):                # 100 ms: exp(-26.8) ~ 2e-12
        v = obs.update(np.full(2, slope * k * DT))
    assert_allclose(v, [slope, slope], rtol=1e-9)


def test_foh_ramp_position_lags_by_lambda_eps_a():
    # pi_1 -> a t - lam eps a: the filtered position lags the ramp by lam eps a
    slope = 2.0
    obs = make_observer('foh')
    for k in range(101):
        obs.update(np.full(2, slope * k * DT))
    x1 = slope * 100 * DT
    assert_allclose(obs.position_rad, [x1 - 4.0 * EPS * slope, x1 - 2.0 * EPS * slope],
                    rtol=1e-9)


def zoh_ramp_velocity_ratio(lam: float) -> float:
    """Steady x2_hat / a of a ZOH observer fed a sampled ramp x1_k = a t_k.

    The held staircase is the ramp minus a sawtooth of height a h.  The ramp alone
    gives pi_2 = eps a; the sawtooth's periodic response at the sample instants,
    p = Phi p + a h Gamma2 with Gamma2 = (A^-2 (Phi - I) - h A^-1) B / h, gives
    p = a ([-lam eps, eps] + h (I - Phi)^-1 [1, 0]).  So pi_2 = eps a - p_2
    = -a h [(I - Phi)^-1]_21 = -a h Phi_21 / det(I - Phi), the same for both holds
    (zoh_newest adds the constant a h, whose steady response has pi_2 = 0).
    As h -> 0, (I - Phi)^-1 -> -A^-1 / h and the ratio -> 1.
    """
    phi = hand_expm(lam, DT)
    return -(DT / EPS) * phi[1, 0] / np.linalg.det(np.eye(2) - phi)


@pytest.mark.parametrize('method', ['zoh_newest', 'zoh_previous'])
def test_zoh_ramp_velocity_estimate_settles_below_the_true_velocity(method):
    # The hold is exact only for a staircase: at 1 kHz with poles up to 3732 rad/s the
    # estimate of a constant velocity settles 6.8 % (lam 4) / 7.9 % (lam 2) low.
    slope = 0.8
    obs = make_observer(method)
    for k in range(101):
        v = obs.update(np.full(2, slope * k * DT))
    ratio = [zoh_ramp_velocity_ratio(lam) for lam in LAMBDA]
    assert_allclose(v / slope, ratio, rtol=1e-8)
    assert_allclose(ratio, [0.932369, 0.920674], atol=1e-6)


# ----------------------------------------------------- ZOH previous: exact for a step
@pytest.mark.parametrize('level', [0.14, -1.0])
def test_zoh_previous_samples_equal_the_analytic_step_response(level):
    n = 40
    t = np.arange(n) * DT
    samples = np.full((n, 2), level)               # first sample (t = 0) is c too
    got = run(make_observer('zoh_previous'), samples)
    for j, lam in enumerate(LAMBDA):
        expected = np.array([step_response(lam, level, tk) for tk in t])
        assert_allclose(got[:, j, 0], expected[:, 0], rtol=1e-9, atol=1e-12 * abs(level))
        # pi_2 is ~ eps c at most: compare relative to that scale
        assert_allclose(got[:, j, 1] / (EPS * abs(level)), expected[:, 1] / (EPS * abs(level)),
                        atol=1e-9)
    assert_allclose(got[-1, :, 0], [level, level], rtol=1e-4)   # settles on the level


def test_zoh_previous_uses_the_older_sample():
    # pi_1 = Phi pi_0 + Gamma1 x1_0 = Gamma1 * 0: a jump in the second sample is not
    # seen until the third update
    obs = make_observer('zoh_previous')
    obs.update(np.zeros(2))
    obs.update(np.ones(2))
    assert_allclose(obs.pi, np.zeros((2, 2)), atol=0)
    obs.update(np.ones(2))
    assert np.all(obs.pi[:, 1] > 0.0)


# ------------------------------------------------------------- ZOH newest semantics
def test_zoh_newest_is_phi_pi_plus_gamma1_times_the_newest_sample():
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(30, 2)).cumsum(axis=0) * 1e-3
    got = run(make_observer('zoh_newest'), samples)
    for j, lam in enumerate(LAMBDA):
        phi = hand_expm(lam, DT)
        gamma1 = np.array([1.0 - phi[1, 1] - lam * phi[0, 1], phi[0, 1]])
        pi = np.zeros(2)                             # t_0: initial condition, input only
        assert_allclose(got[0, j], pi, atol=0)
        for k in range(1, len(samples)):
            pi = phi @ pi + gamma1 * samples[k, j]   # x1_k, the sample just taken
            assert_allclose(got[k, j], pi, rtol=1e-10, atol=1e-15)


def test_zoh_newest_step_is_the_step_response_one_sample_early():
    # With x1 = 0 at t_0 and c from t_1 on, holding the newest sample over (t_0, t_1]
    # means the plant of the observer sees a step at t_0: pi_k = step_response(t_k).
    level = 0.5
    samples = np.full((15, 2), level)
    samples[0] = 0.0
    got = run(make_observer('zoh_newest'), samples)
    for j, lam in enumerate(LAMBDA):
        for k in range(15):
            expected = step_response(lam, level, k * DT)
            assert_allclose(got[k, j, 0], expected[0], rtol=1e-9, atol=1e-15)
            assert got[k, j, 1] / (EPS * level) == pytest.approx(
                expected[1] / (EPS * level), abs=1e-9)


def test_first_update_only_initialises_the_history():
    for method in ('zoh_newest', 'zoh_previous', 'foh', 'euler'):
        obs = make_observer(method)
        v = obs.update(np.array([0.3, -0.2]))
        assert_allclose(v, np.zeros(2), atol=0)
        assert_allclose(obs.pi, np.zeros((2, 2)), atol=0)


def test_reset_restores_the_initial_condition():
    obs = make_observer('zoh_newest')
    for k in range(5):
        obs.update(np.full(2, 0.1 * k))
    obs.reset()
    assert_allclose(obs.pi, np.zeros((2, 2)), atol=0)
    assert_allclose(obs.update(np.ones(2)), np.zeros(2), atol=0)   # history cleared too


def peak_after_restart(restart_position) -> float:
    """max |x2_hat| over 50 ms after a restart, the arm resting at 0.1 rad."""
    obs = make_observer('zoh_newest')
    obs.reset(restart_position)
    return max(float(np.max(np.abs(obs.update(np.full(2, 0.1))))) for _ in range(50))


def test_a_restart_at_the_measured_position_does_not_peak():
    # at zero, the high-gain observer peaks (37 rad/s here), which the controller's
    # velocity limit (20 rad/s) takes for a runaway arm (seen on the graph: 27 rad/s)
    assert peak_after_restart(None) > 20.0
    assert peak_after_restart(np.full(2, 0.1)) < 1e-9       # at its equilibrium
    obs = make_observer('zoh_newest')
    obs.reset(np.array([0.1, -0.2]))
    assert_allclose(obs.pi, [[0.1, 0.0], [-0.2, 0.0]], atol=0)


def test_a_gap_is_bridged_on_the_line_between_the_samples_not_as_a_step():
    # a ramp of 0.5 rad/s sampled at 1 kHz, then 60 samples lost
    slope, gap = 0.5, 60
    full, bridged, held = (make_observer('zoh_newest') for _ in range(3))
    for k in range(500 + gap):
        x = np.full(2, slope * k * DT)
        v_full = full.update(x)
        if k < 500:
            bridged.update(x)
            held.update(x)
    v_bridged = bridged.update_over_gap(x, gap)
    for _ in range(gap):                      # the node's old way: the newest, held
        v_held = held.update(x)
    # on a ramp the line is the lost samples themselves: as if none had been lost;
    # held, the observer saw a 30 mrad step and then no motion at all
    assert_allclose(v_bridged, v_full, rtol=1e-9)
    assert np.max(np.abs(v_held - v_full)) > 0.4


def test_a_gap_of_one_tick_is_exactly_update():
    a, b = make_observer('zoh_newest'), make_observer('zoh_newest')
    for k in range(20):
        x = np.array([0.01 * k, -0.02 * k])
        assert_allclose(a.update_over_gap(x, 1), b.update(x), atol=0)
    assert_allclose(a.pi, b.pi, atol=0)


def test_velocity_is_pi2_over_epsilon():
    obs = make_observer('foh')
    obs.pi = [[1.0, 2e-3], [3.0, -5e-4]]
    assert_allclose(obs.velocity_radps, [2.0, -0.5])
    assert_allclose(obs.position_rad, [1.0, 3.0])


# ------------------------------------------------------------------------ stability
@pytest.mark.parametrize('method', ['zoh_newest', 'zoh_previous', 'foh'])
@pytest.mark.parametrize('lam', LAMBDA)
def test_exact_discretizations_are_stable(method, lam):
    phi, _, _ = discretize(*observer_matrices(EPS, lam), DT, method)
    eig = np.linalg.eigvals(phi)
    assert np.max(np.abs(eig)) < 1.0
    if lam == 4.0:
        # eigenvalues e^{s h}: e^{-0.26795} = 0.76495 and e^{-3.73205} = 0.02394
        assert_allclose(np.sort(np.abs(eig)), [math.exp(-3.7320508), math.exp(-0.2679492)],
                        rtol=1e-6)


def test_euler_is_unstable_with_spectral_radius_2_73():
    # Phi = I + h A, eigenvalues 1 + h s; the fast root s = -3732.05 gives
    # |1 - 3.73205| = 2.73205 (the slow one 1 - 0.26795 = 0.73205)
    phi, gamma1, gamma2 = discretize(*observer_matrices(EPS, 4.0), DT, 'euler')
    assert_allclose(phi, [[1.0, 1.0], [-1.0, -3.0]])
    assert_allclose(gamma1, [0.0, 1.0])
    assert_allclose(gamma2, np.zeros(2), atol=0)
    radius = np.max(np.abs(np.linalg.eigvals(phi)))
    assert radius == pytest.approx(abs(1.0 + DT * (-2.0 - math.sqrt(3.0)) / EPS), rel=1e-12)
    assert radius == pytest.approx(2.7320508, rel=1e-7)


def test_euler_phi_of_the_double_root_joint_is_nilpotent():
    # lam = 2: Phi = I + h A = [[1, 1], [-1, -1]], Phi^2 = 0 (eigenvalues 1 - h/eps = 0):
    # only joint 1 (lam = 4) makes the Euler observer diverge.
    phi, _, _ = discretize(*observer_matrices(EPS, 2.0), DT, 'euler')
    assert_allclose(phi, [[1.0, 1.0], [-1.0, -1.0]])
    assert_allclose(phi @ phi, np.zeros((2, 2)), atol=0)


def test_euler_observer_diverges_on_a_constant_input():
    obs = make_observer('euler')
    for _ in range(40):
        obs.update(np.full(2, 0.1))
    assert np.max(np.abs(obs.velocity_radps)) > 1e6


def test_unknown_discretization_raises():
    with pytest.raises(ValueError, match="discretization: expected one of .*'tustin'"):
        discretize(*observer_matrices(EPS, 4.0), DT, 'tustin')
