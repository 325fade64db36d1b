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

Every formula is written once: the elementwise kernels (:func:`backstepping`,
:func:`robust_term`, :func:`model_based_torque`, :func:`nn_torque`) take plain floats of
a single run or (B, 2) / (B,) arrays of a batch, and the network's BLAS products
(:func:`network_gram`, :func:`adapt_weights`) take the stack [W_1; W_2; S], (3, l) or
(B, 3, l).  The law classes are the single run's state around them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_config.schema import ControllerParams, GainSet, RobotParams, RobustParams, Scenario
from rehab_controller.rbf import RBFNetwork
from rehab_controller.reference import ReferenceSample
from rehab_plant.dynamics import FLOATS, ArmConstants, Ops, jacobian_at, rigid_body_terms

__all__ = ['LawOutput', 'BacksteppingErrors', 'backstepping', 'backstepping_errors',
           'robust_term', 'model_based_torque', 'nn_torque', 'network_gram', 'adaptation_matrix',
           'adapt_weights', 'adapted_norm', 'weight_norms', 'ModelBasedLaw', 'StateFeedbackLaw',
           'OutputFeedbackLaw', 'make_law']

Pair = tuple[float, float]


def _pair(values) -> Pair:
    """A 2-vector as two floats (tolist() of a float64 array: the same values)."""
    if type(values) is tuple:          # the offline loop's pairs of floats, as they are
        return values
    if isinstance(values, np.ndarray):
        return values.tolist()
    return float(values[0]), float(values[1])


class BacksteppingErrors(NamedTuple):
    z1: Pair            # [rad]
    alpha1: Pair        # [rad/s]
    z2: Pair            # [rad/s]
    alpha1_dot: Pair    # [rad/s^2]


class LawOutput(NamedTuple):
    torque_nm: Pair           # unsaturated
    errors: BacksteppingErrors
    nn_torque_nm: Pair        # W^T S(Z); zeros for the model-based law
    robust_torque_nm: Pair    # the robust term as added to tau
    weight_norm: Pair         # ||W_i|| after this tick's update


# ----------------------------------------------------------------- elementwise kernels
def backstepping(k1, q, v, qd, vd, ad):
    """z1, alpha1, z2 and alpha1' of (14)-(16) for one joint (floats) or elementwise.

    k1 [1/s], q [rad], v (measured or estimated) [rad/s], q_d [rad], q_d' [rad/s],
    q_d'' [rad/s^2]  ->  (z1 [rad], alpha1 [rad/s], z2 [rad/s], alpha1' [rad/s^2]).
    """
    z1 = q - qd
    alpha1 = -k1 * z1 + vd
    return z1, alpha1, v - alpha1, -k1 * (v - vd) + ad


def backstepping_errors(k1, position_rad, velocity_radps, ref: ReferenceSample
                        ) -> BacksteppingErrors:
    """:func:`backstepping` of both joints for diagonal K1 = diag(k1), as pairs."""
    k, q, v = _pair(k1), _pair(position_rad), _pair(velocity_radps)
    qd, vd, ad = _pair(ref.position_rad), _pair(ref.velocity_radps), \
        _pair(ref.acceleration_radps2)
    a = backstepping(k[0], q[0], v[0], qd[0], vd[0], ad[0])
    b = backstepping(k[1], q[1], v[1], qd[1], vd[1], ad[1])
    return BacksteppingErrors(*zip(a, b, strict=True))


def robust_term(params: RobustParams, j11, j12, j21, j22, z2_1, z2_2, ops: Ops = FLOATS):
    """The term *subtracted* in (23): sgn(z2) (.) J^T f_bar, or a variant [N m].

    ``term='paper'`` uses J^T f_bar as printed; ``'bounded'`` uses |J^T| f_bar, which
    does bound z2^T J^T f when J^T has negative entries.  ``sign='boundary_layer'``
    replaces sgn(z2) by sat(z2 / width) to reduce chattering.  J entries [m/rad] and
    z2 [rad/s] are floats or arrays (elementwise).

    Returns
    -------
    (term_1, term_2)
        [N m], zeros for ``term='none'``.
    """
    if params.term == 'none':
        return 0.0 * z2_1, 0.0 * z2_2
    if params.term == 'bounded':
        j11, j12, j21, j22 = abs(j11), abs(j12), abs(j21), abs(j22)
    f1, f2 = (float(v) for v in params.force_bound_n)
    gain1, gain2 = j11 * f1 + j21 * f2, j12 * f1 + j22 * f2
    if params.sign == 'boundary_layer':
        width = params.boundary_layer_width
        switch1 = ops.minimum(ops.maximum(z2_1 / width, -1.0), 1.0)
        switch2 = ops.minimum(ops.maximum(z2_2 / width, -1.0), 1.0)
    else:
        switch1, switch2 = ops.sign(z2_1), ops.sign(z2_2)
    return switch1 * gain1, switch2 * gain2


def model_based_torque(arm: ArmConstants, ops: Ops, k2_1, k2_2, q1, q2, v1, v2,
                       errors_1, errors_2, f1, f2):
    """Law (21): tau = -z1 - K2 z2 + J^T f + C(q, v) alpha1 + G(q) + M(q) alpha1',
    elementwise; ``errors_i`` is :func:`backstepping` of joint i.  Returns (tau_1, tau_2)."""
    z1a, al1, z2a, ald1 = errors_1
    z1b, al2, z2b, ald2 = errors_2
    m11, m12, m22, n1, n2 = rigid_body_terms(arm, ops.sin, ops.cos, q1, q2, v1, v2, al1, al2,
                                             f1, f2)
    return (-z1a - k2_1 * z2a + (n1 + m11 * ald1 + m12 * ald2),
            -z1b - k2_2 * z2b + (n2 + m12 * ald1 + m22 * ald2))


def nn_torque(k2, z1, z2, robust, nn):
    """(23)/(42): tau_i = -z1_i - k2_i z2_i + robust_i + W_i^T S, elementwise [N m]."""
    return -z1 - k2 * z2 + robust + nn


# ---------------------------------------------------------------- the network's products
# The weights live in a stack [W_1; W_2; S], (3, l) for one run or (B, 3, l) for B: S(Z)
# is written into its last row, and one product of the stack with itself gives W_i^T S,
# ||W_i||^2 and S.S, one more the adapted weights.
def network_gram(stack: np.ndarray) -> tuple:
    """The products of the stack's rows that a tick needs: (||W_1||^2, ||W_2||^2, W_1^T S,
    W_2^T S [N m], S.S), floats for a (3, l) stack or (B,) arrays for (B, 3, l).

    One run: one product of the stack with its transpose (a 3 x 3 Gram).  B runs: two
    vecdot ufuncs (a stacked matmul would call BLAS B times)."""
    if stack.ndim == 2:
        (ww1, _, ws1), (_, ww2, ws2), (_, _, ss) = stack.dot(stack.T).tolist()
        return ww1, ww2, ws1, ws2, ss
    ww1, ww2, ss = np.vecdot(stack, stack).T
    ws1, ws2 = np.vecdot(stack[:, :2], stack[:, 2:3]).T
    return ww1, ww2, ws1, ws2, ss


def adaptation_matrix(decay1, decay2, batch: int | None = None) -> np.ndarray:
    """[[d_1, 0, -r_1], [0, d_2, -r_2]] of :func:`adapt_weights`, (2, 3), or (B, 2, 3) for
    ``batch`` = B, with ``decay_i`` = 1 - dt Gamma_i sigma_i (floats or (B,) arrays) and the
    column of the rates r_i = dt Gamma_i z2_i left at 0 (set each tick: ``m[..., i, 2] =
    -r_i``)."""
    m = np.zeros((2, 3) if batch is None else (batch, 2, 3))
    m[..., 0, 0], m[..., 1, 1] = decay1, decay2
    return m


def adapt_weights(step: np.ndarray, stack: np.ndarray, out: np.ndarray,
                  work: np.ndarray | None = None) -> np.ndarray:
    """(25)/(43), explicit Euler: W_i <- decay_i W_i - (dt Gamma_i z2_i) S, as ``step``
    (:func:`adaptation_matrix`) times the stack [W_1; W_2; S], into ``out``: (2, l), not
    the stack's rows, or (B, 2, l), which may be the stack's weight rows (in place), with
    ``work`` a buffer of its shape (kept by the caller: a fresh one every tick would be
    mapped and faulted in again at this size)."""
    if stack.ndim == 2:
        return step.dot(stack, out=out)
    # B runs: the same product, elementwise on its non-zero entries (a stacked matmul
    # would call BLAS B times): out_i = d_i W_i + (-r_i) S
    np.multiply(step[:, :, 2:], stack[:, 2:3], out=work)
    np.multiply(step[:, :, :2].diagonal(axis1=1, axis2=2)[..., None], stack[:, :2], out=out)
    out += work
    return out


def adapted_norm(ww, ws, ss, decay, rate_z2, ops: Ops = FLOATS):
    """||decay W - rate_z2 S|| of one row from this tick's Gram entries (W.W, W^T S, S.S),
    elementwise: decay^2 W.W - 2 decay rate_z2 W^T S + rate_z2^2 S.S, under the root."""
    return ops.sqrt(ops.maximum(decay * decay * ww - 2.0 * decay * rate_z2 * ws
                                + rate_z2 * rate_z2 * ss, 0.0))


def weight_norms(weights: np.ndarray, bound) -> np.ndarray:
    """||W_i||, (2,) or (B, 2), after projection onto ||W_i|| <= bound (radial; in place).

    ``bound``: a float or (B, 1) [same units as W]; None for no projection."""
    norms = np.sqrt(np.vecdot(weights, weights))
    if bound is not None and (norms > bound).any():
        over = norms > bound
        weights *= np.where(over, bound / np.where(over, norms, 1.0), 1.0)[..., None]
        norms = np.sqrt(np.vecdot(weights, weights))
    return norms


# ------------------------------------------------------------------------ the laws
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
        self.arm = ArmConstants.of(nominal_robot)
        self._k1, self._k2 = _pair(gains.k1), _pair(gains.k2)
        self._change = (None if mass_change is None else
                        (mass_change[0], ArmConstants.of(nominal_robot.with_masses(
                            mass_change[1]))))

    def model_at(self, t_s: float) -> ArmConstants:
        """The model the law uses at ``t_s`` (the changed one from the change on)."""
        if self._change is not None and t_s >= self._change[0] - 1e-12:
            return self._change[1]
        return self.arm

    def update(self, t_s: float, position_rad, velocity_radps, ref: ReferenceSample,
               force_n, dt_s: float) -> LawOutput:
        """Torque of law (21).

        Parameters
        ----------
        t_s : float
            Time of the sample [s].
        position_rad : (2,) array_like
            q [rad].
        velocity_radps : (2,) array_like
            q' [rad/s], measured or estimated.
        ref : ReferenceSample
            q_d (2,) [rad], q_d' (2,) [rad/s] and q_d'' (2,) [rad/s^2] at ``t_s``.
        force_n : (2,) array_like
            Measured end-point force [N] (used by the model-based law only).
        dt_s : float
            Loop period [s].

        Returns
        -------
        LawOutput
            Unsaturated torque [N m] and what went into it, as pairs of floats.
        """
        e = backstepping_errors(self._k1, position_rad, velocity_radps, ref)
        (q1, q2), (v1, v2), (f1, f2) = (_pair(position_rad), _pair(velocity_radps),
                                        _pair(force_n))
        torque = model_based_torque(self.model_at(t_s), FLOATS, *self._k2, q1, q2, v1, v2,
                                    [x[0] for x in e], [x[1] for x in e], f1, f2)
        zero = (0.0, 0.0)
        return LawOutput(torque, e, zero, zero, zero)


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
        self._bound = None if math.isinf(self.weight_bound) else self.weight_bound
        # [W_1; W_2; S] (network_gram), and a second stack the adapted weights go to
        self._stack = np.zeros((3, self.network.size))
        self._spare = np.zeros_like(self._stack)
        self.gamma = np.asarray(nn.gamma, dtype=float)
        self.sigma = np.asarray(nn.sigma, dtype=float)
        self.l1, self.l2 = float(link_length_m[0]), float(link_length_m[1])
        self._k1, self._k2 = _pair(gains.k1), _pair(gains.k2)
        self._dt_s = None

    @property
    def weight_rows(self) -> np.ndarray:
        """W_hat as (2, l): row i is W_i (a view: writing to it sets the weights)."""
        return self._stack[:2]

    @property
    def weights(self) -> np.ndarray:
        """W_hat as in the paper, (l, 2): column i is W_i (a view)."""
        return self.weight_rows.T

    def update(self, t_s: float, position_rad, velocity_radps, ref: ReferenceSample,
               force_n, dt_s: float) -> LawOutput:
        """Torque of (23)/(42), then one explicit-Euler step of (25)/(43).

        Parameters and result as :meth:`ModelBasedLaw.update`; ``force_n`` is unused.
        A non-finite torque skips the adaptation, so one bad sample cannot poison the
        weights.
        """
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._rate = (dt_s * self.gamma).tolist()                    # dt Gamma_i
            self._decay = (1.0 - dt_s * self.gamma * self.sigma).tolist()  # 1 - dt Gamma_i sigma_i
            self._adaptation = adaptation_matrix(*self._decay)
        (k11, k12), (k21, k22) = self._k1, self._k2
        q, v, qd, vd, ad = (position_rad, velocity_radps, ref.position_rad,
                            ref.velocity_radps, ref.acceleration_radps2)
        # the offline loop's values are pairs of floats already; the nodes' may be arrays
        if not (type(q) is type(v) is type(qd) is type(vd) is type(ad) is tuple):
            q, v, qd, vd, ad = (_pair(x) for x in (q, v, qd, vd, ad))
        (q1, q2), (v1, v2), (qd1, qd2), (vd1, vd2), (ad1, ad2) = q, v, qd, vd, ad
        z1a, al1, z2a, ald1 = backstepping(k11, q1, v1, qd1, vd1, ad1)
        z1b, al2, z2b, ald2 = backstepping(k12, q2, v2, qd2, vd2, ad2)
        stack = self._stack
        self.network.basis((q1, q2, v1, v2, al1, al2, ald1, ald2), out=stack[2])
        w11, w22, nn1, nn2, ss = network_gram(stack)
        r1 = r2 = 0.0
        if self.use_robust_term:
            term1, term2 = robust_term(self.params.robust,
                                       *jacobian_at(self.l1, self.l2, q1, q2), z2a, z2b)
            r1, r2 = -term1, -term2
        t1, t2 = nn_torque(k21, z1a, z2a, r1, nn1), nn_torque(k22, z1b, z2b, r2, nn2)
        if math.isfinite(t1) and math.isfinite(t2):
            (rate1, rate2), (decay1, decay2) = self._rate, self._decay
            rz1, rz2 = rate1 * z2a, rate2 * z2b
            spare, step = self._spare, self._adaptation
            step[0, 2], step[1, 2] = -rz1, -rz2
            adapt_weights(step, stack, out=spare[:2])
            self._stack, self._spare = spare, stack
            norms = (adapted_norm(w11, nn1, ss, decay1, rz1),
                     adapted_norm(w22, nn2, ss, decay2, rz2))
        else:
            norms = (math.sqrt(w11), math.sqrt(w22))
        if self._bound is not None and max(norms) > self._bound:
            norms = tuple(weight_norms(self.weight_rows, self._bound).tolist())
        return LawOutput((t1, t2), BacksteppingErrors((z1a, z1b), (al1, al2), (z2a, z2b),
                                                      (ald1, ald2)),
                         (nn1, nn2), (r1, r2), norms)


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
