"""The paper's three control laws, on numpy arrays, with dt passed as a float.

Shared backstepping errors (14)-(15), for measured or estimated velocity v:

    z1 = q - q_d,   alpha1 = -K1 z1 + q_d',   z2 = v - alpha1,
    alpha1' = -K1 (v - q_d') + q_d''

* ModelBasedLaw  (21): tau = -z1 - K2 z2 + J^T f + C(q, v) alpha1 + G(q) + M(q) alpha1'
* StateFeedbackLaw (23)+(25): tau = -z1 - K2 z2 - robust + W^T S(Z),
  W_i' = -Gamma_i (S(Z) z2_i + sigma_i W_i),  Z = [q, v, alpha1, alpha1']
  (and, for a profile with a finite ``weight_bound``, projection onto ||W_i|| <= bound)
* OutputFeedbackLaw (42)+(43): the same with v = x2_hat and no robust term.

Each law returns the unsaturated torque; torque limits and fault handling live in
:mod:`rehab_controller.controller`.  The weight update is explicit Euler at the loop
period: its fastest rate is Gamma*sigma = 0.2 1/s, far below 1/dt.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_config.schema import ControllerParams, GainSet, RobotParams, RobustParams, Scenario
from rehab_controller.rbf import RBFNetwork
from rehab_controller.reference import ReferenceSample
from rehab_plant.dynamics import TwoLinkArm

__all__ = ['LawOutput', 'BacksteppingErrors', 'backstepping_errors', 'robust_term',
           'ModelBasedLaw', 'StateFeedbackLaw', 'OutputFeedbackLaw', 'make_law']


def _pair(values) -> tuple[float, float]:
    """A (2,) vector as two floats (tolist() of a float64 array: the same values)."""
    if isinstance(values, np.ndarray):
        return values.tolist()
    return float(values[0]), float(values[1])


class BacksteppingErrors(NamedTuple):
    z1: np.ndarray            # (2,) [rad]
    alpha1: np.ndarray        # (2,) [rad/s]
    z2: np.ndarray            # (2,) [rad/s]
    alpha1_dot: np.ndarray    # (2,) [rad/s^2]


class LawOutput(NamedTuple):
    torque_nm: np.ndarray        # (2,) unsaturated
    errors: BacksteppingErrors
    nn_torque_nm: np.ndarray     # (2,) W^T S(Z); zeros for the model-based law
    robust_torque_nm: np.ndarray  # (2,) the robust term as added to tau
    weight_norm: np.ndarray      # (2,) ||W_i|| after this tick's update


def backstepping_errors(k1: np.ndarray, position_rad: np.ndarray, velocity_radps: np.ndarray,
                        ref: ReferenceSample) -> BacksteppingErrors:
    """z1, alpha1, z2 and alpha1' of (14)-(16) for diagonal K1 = diag(k1).

    Parameters
    ----------
    k1 : (2,) ndarray
        Diagonal of K1 [1/s].
    position_rad : (2,) ndarray
        q [rad].
    velocity_radps : (2,) ndarray
        Measured or estimated q' [rad/s].
    ref : ReferenceSample
        q_d (2,) [rad], q_d' (2,) [rad/s] and q_d'' (2,) [rad/s^2] at t.

    Returns
    -------
    BacksteppingErrors
        z1 (2,) [rad], alpha1 (2,) [rad/s], z2 (2,) [rad/s], alpha1' (2,) [rad/s^2].
    """
    # Written per joint on floats: it runs every tick and numpy's per-call cost on
    # (2,) arrays is larger than the arithmetic.
    out = []
    for j in range(2):
        k, q, v = float(k1[j]), float(position_rad[j]), float(velocity_radps[j])
        qd, vd = float(ref.position_rad[j]), float(ref.velocity_radps[j])
        z1 = q - qd
        alpha1 = -k * z1 + vd
        out.append((z1, alpha1, v - alpha1, -k * (v - vd) + float(ref.acceleration_radps2[j])))
    (a, b, c, d), (e, f, g, h) = out
    return BacksteppingErrors(np.array((a, e)), np.array((b, f)), np.array((c, g)),
                              np.array((d, h)))


def robust_term(params: RobustParams, jacobian: np.ndarray, z2: np.ndarray) -> np.ndarray:
    """The term *subtracted* in (23): sgn(z2) (.) J^T f_bar, or a variant (2,) [N m].

    ``term='paper'`` uses J^T f_bar as printed; ``'bounded'`` uses |J^T| f_bar, which
    does bound z2^T J^T f when J^T has negative entries.  ``sign='boundary_layer'``
    replaces sgn(z2) by sat(z2 / width) to reduce chattering.

    Parameters
    ----------
    params : RobustParams
        term, sign, boundary-layer width [rad/s] and f_bar (2,) [N].
    jacobian : (2, 2) ndarray
        J(q) [m/rad].
    z2 : (2,) ndarray
        [rad/s].

    Returns
    -------
    (2,) ndarray
        The term [N m] (zeros for ``term='none'``).
    """
    if params.term == 'none':
        return np.zeros(2)
    jt = jacobian.T
    gain = (np.abs(jt) if params.term == 'bounded' else jt) @ params.force_bound_n
    if params.sign == 'boundary_layer':
        switch = np.clip(z2 / params.boundary_layer_width, -1.0, 1.0)
    else:
        switch = np.sign(z2)
    return switch * gain


class ModelBasedLaw:
    """Law (21) with the measured handle force and a model of the arm.

    The paper calls (21) the law that "requires the fully-known system dynamics".
    With ``mass_change`` given (time [s], link masses [kg]) the law switches to the
    changed model at that time, i.e. it knows the plant exactly; without it, it keeps
    the nominal Table 1 model (``controller.model_based_knows_mass_change``).
    """

    uses_force = True
    uses_velocity_estimate = False

    def __init__(self, gains: GainSet, nominal_robot: RobotParams,
                 mass_change: tuple[float, np.ndarray] | None = None):
        self.gains = gains
        self.arm = TwoLinkArm(nominal_robot)
        self._change = (None if mass_change is None else
                        (mass_change[0], TwoLinkArm(nominal_robot.with_masses(mass_change[1]))))

    def update(self, t_s: float, position_rad: np.ndarray, velocity_radps: np.ndarray,
               ref: ReferenceSample, force_n: np.ndarray, dt_s: float) -> LawOutput:
        """Torque of law (21).

        Parameters
        ----------
        t_s : float
            Time of the sample [s].
        position_rad : (2,) ndarray
            q [rad].
        velocity_radps : (2,) ndarray
            q' [rad/s], measured or estimated.
        ref : ReferenceSample
            q_d (2,) [rad], q_d' (2,) [rad/s] and q_d'' (2,) [rad/s^2] at ``t_s``.
        force_n : (2,) ndarray or None
            Measured end-point force [N] (used by the model-based law only).
        dt_s : float
            Loop period [s].

        Returns
        -------
        LawOutput
            Unsaturated torque (2,) [N m] and what went into it.
        """
        e = backstepping_errors(self.gains.k1, position_rad, velocity_radps, ref)
        arm = self.arm
        if self._change is not None and t_s >= self._change[0] - 1e-12:
            arm = self._change[1]
        model = (arm.jacobian(position_rad).T @ force_n
                 + arm.coriolis_matrix(position_rad, velocity_radps) @ e.alpha1
                 + arm.gravity(position_rad)
                 + arm.mass_matrix(position_rad) @ e.alpha1_dot)
        torque = -e.z1 - self.gains.k2 * e.z2 + model
        zero = np.zeros(2)
        return LawOutput(torque, e, zero, zero.copy(), zero.copy())


class _AdaptiveNNLaw:
    """Shared body of (23)+(25) and (42)+(43)."""

    uses_force = False
    use_robust_term = True

    def __init__(self, gains: GainSet, params: ControllerParams, link_length_m: np.ndarray):
        self.gains = gains
        self.params = params
        nn = params.nn
        self.network = RBFNetwork.from_params(nn)
        self.weight_bound = float(nn.weight_bound)      # inf: no projection
        # W_hat stored as (2, l): row i is W_i, contiguous for the per-joint products.
        self.weight_rows = np.zeros((2, self.network.size))
        self.gamma = np.asarray(nn.gamma, dtype=float)
        self.sigma = np.asarray(nn.sigma, dtype=float)
        self.l1, self.l2 = float(link_length_m[0]), float(link_length_m[1])
        self._k1 = tuple(float(v) for v in gains.k1)
        self._k2 = tuple(float(v) for v in gains.k2)
        self._step = np.empty((2, self.network.size))
        self._step_coefficients = np.empty((2, 1))
        # (2, 1, l) @ (2, l, 1) views of the weights for ||W_i||^2 (valid: W is only
        # ever changed in place)
        self._w_as_rows = self.weight_rows[:, None, :]
        self._w_as_columns = self.weight_rows[:, :, None]
        self._norm_sq = np.empty((2, 1, 1))
        self._norm_sq_flat = self._norm_sq.reshape(2)
        self._dt_s = None

    @property
    def weights(self) -> np.ndarray:
        """W_hat as in the paper, (l, 2): column i is W_i (a view)."""
        return self.weight_rows.T

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        # Kinematics only (link lengths), which the robust term (23) needs anyway.
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        return np.array([[-(self.l1 * s1 + self.l2 * s12), -self.l2 * s12],
                         [self.l1 * c1 + self.l2 * c12, self.l2 * c12]])

    def update(self, t_s: float, position_rad: np.ndarray, velocity_radps: np.ndarray,
               ref: ReferenceSample, force_n: np.ndarray | None, dt_s: float) -> LawOutput:
        """Torque of (23)/(42), then one explicit-Euler step of (25)/(43).

        Parameters and result as :meth:`ModelBasedLaw.update`; ``force_n`` is unused.
        The arithmetic is :meth:`update_values`; this wraps its floats in arrays.
        """
        torque, errors, nn_torque, robust, norms = self.update_values(
            _pair(position_rad), _pair(velocity_radps),
            (_pair(ref.position_rad), _pair(ref.velocity_radps),
             _pair(ref.acceleration_radps2)), dt_s)
        return LawOutput(np.array(torque), BacksteppingErrors(*map(np.array, errors)),
                         np.array(nn_torque), np.array(robust), np.array(norms))

    def update_values(self, position_rad, velocity_radps, ref_values, dt_s: float):
        """:meth:`update` on plain floats (the offline loop's fast path and the node's).

        Parameters
        ----------
        position_rad, velocity_radps : (float, float)
            q [rad] and q' (measured or estimated) [rad/s].
        ref_values : ((float, float), (float, float), (float, float))
            q_d [rad], q_d' [rad/s] and q_d'' [rad/s^2], as Reference.sample_values.
        dt_s : float
            Loop period [s].

        Returns
        -------
        tuple of (float, float) pairs
            (torque, (z1, alpha1, z2, alpha1'), W^T S, robust term, ||W_i||): the fields
            of LawOutput, unsaturated torque [N m].
        """
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._rate = (dt_s * self.gamma).tolist()            # dt Gamma_i
            decay = 1.0 - dt_s * self.gamma * self.sigma          # 1 - dt Gamma_i sigma_i
            self._decay_column = decay[:, None]                   # (2, 1)
            # one factor for both rows (the paper's profiles): a scalar product, cheaper
            # than the (2, 1) broadcast and the same multiplication per element
            self._decay_scalar = float(decay[0]) if decay[0] == decay[1] else None
        # The (2,) vectors on plain floats (numpy's per-call cost on (2,) arrays is larger
        # than the arithmetic); each element sees the same IEEE operations as in numpy.
        (k11, k12), (k21, k22) = self._k1, self._k2
        q1, q2 = position_rad
        v1, v2 = velocity_radps
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref_values
        z1a, z1b = q1 - qd1, q2 - qd2
        al1, al2 = -k11 * z1a + vd1, -k12 * z1b + vd2
        z2a, z2b = v1 - al1, v2 - al2
        ald1, ald2 = -k11 * (v1 - vd1) + ad1, -k12 * (v2 - vd2) + ad2
        s = self.network.basis_in_place((q1, q2, v1, v2, al1, al2, ald1, ald2))
        w = self.weight_rows
        nn1, nn2 = (w @ s).tolist()
        if self.use_robust_term:
            robust = -robust_term(self.params.robust,
                                  self._jacobian(np.array((q1, q2))), np.array((z2a, z2b)))
            r1, r2 = robust.tolist()
        else:
            r1 = r2 = 0.0
        t1, t2 = -z1a - k21 * z2a + r1 + nn1, -z1b - k22 * z2b + r2 + nn2
        if math.isfinite(t1) and math.isfinite(t2):
            # (25)/(43): W_i' = -Gamma_i (S z2_i + sigma_i W_i), explicit Euler; skipped
            # on a non-finite tick so one bad sample cannot poison the weights.  Both rows
            # at once: W *= decay_i per row, then W -= (rate_i z2_i) S.
            if self._decay_scalar is not None:
                w *= self._decay_scalar
            else:
                w *= self._decay_column
            rate1, rate2 = self._rate
            step, coefficients = self._step, self._step_coefficients
            coefficients[:, 0] = (rate1 * z2a, rate2 * z2b)      # (2, 1): rate_i z2_i
            np.multiply(coefficients, s, out=step)
            w -= step
        # ||W_i||^2 as one stacked product: per row the same dot kernel as w[i] @ w[i]
        np.matmul(self._w_as_rows, self._w_as_columns, out=self._norm_sq)
        sq1, sq2 = self._norm_sq_flat.tolist()
        norms = (math.sqrt(sq1), math.sqrt(sq2))
        if norms[0] > self.weight_bound or norms[1] > self.weight_bound:
            norms = tuple(self._project(np.array(norms)).tolist())
        return ((t1, t2), ((z1a, z1b), (al1, al2), (z2a, z2b), (ald1, ald2)), (nn1, nn2),
                (r1, r2), norms)

    def _project(self, norms: np.ndarray) -> np.ndarray:
        """Projection onto ||W_i|| <= weight_bound (radial), after the Euler step."""
        w = self.weight_rows
        for i in range(2):
            if norms[i] > self.weight_bound:
                w[i] *= self.weight_bound / norms[i]
        return np.array((math.sqrt(w[0] @ w[0]), math.sqrt(w[1] @ w[1])))


class StateFeedbackLaw(_AdaptiveNNLaw):
    """(23) + (25): measured velocity, robust term against the user force."""

    uses_velocity_estimate = False


class OutputFeedbackLaw(_AdaptiveNNLaw):
    """(42) + (43): velocity from the high-gain observer, no robust term."""

    uses_velocity_estimate = True
    use_robust_term = False


def make_law(mode: str, gains: GainSet, params: ControllerParams, robot: RobotParams,
             scenario: Scenario | None = None):
    """The law for ``mode``.

    Parameters
    ----------
    mode : {'model_based', 'state_feedback', 'output_feedback'}
    gains : GainSet
        Diagonals of K1 [1/s] and K2, each (2,).
    params : ControllerParams
        Network profile, robust term and what the model-based law knows.
    robot : RobotParams
        The nominal model (model_based), or just the link lengths [m] (the NN laws).
    scenario : Scenario, optional
        Its mass change is given to the model-based law when it is to know it.

    Returns
    -------
    ModelBasedLaw, StateFeedbackLaw or OutputFeedbackLaw
    """
    if mode == 'model_based':
        change = None
        if scenario is not None and scenario.has_mass_change and \
                params.model_based_knows_mass_change:
            change = (scenario.mass_change_time_s, scenario.mass_change_link_mass_kg)
        return ModelBasedLaw(gains, robot, change)
    if mode == 'state_feedback':
        return StateFeedbackLaw(gains, params, robot.link_length_m)
    if mode == 'output_feedback':
        return OutputFeedbackLaw(gains, params, robot.link_length_m)
    raise ValueError(f'mode: expected model_based, state_feedback or output_feedback, '
                     f'got {mode!r}')
