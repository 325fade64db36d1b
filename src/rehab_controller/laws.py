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

Every law is a :class:`ControlLaw`, registered by name in the config's ``laws`` table
(rehab_config.registry), and its tick is written once, in its ``step``: the single
run calls it with ``FLOATS`` on pairs of floats (:meth:`ControlLaw.update`), the batch
with ``ARRAYS`` on pairs of (B,) arrays (:meth:`ControlLaw.batched`).  The elementwise
kernels (:func:`backstepping`, :func:`robust_term`, :func:`model_based_torque`,
:func:`nn_torque`) take the math module first, like every kernel of the numeric core.
The network's weights are the one thing stored differently: one run's stack
[W_1; W_2; S], (3, l) (:class:`RunWeights`) or a batch's weights (B, 2, l) and basis
(B, l) (:class:`BatchWeights`), with the same methods.
"""
from __future__ import annotations

import abc
import copy
import math
from collections.abc import Sequence
from typing import ClassVar, NamedTuple

import numpy as np

from rehab_config.schema import (
    ControllerParams,
    GainSet,
    RobotParams,
    RobustParams,
    StackConfig,
)
from rehab_controller.rbf import RBFNetwork
from rehab_controller.reference import ReferenceSample
from rehab_plant.dynamics import FLOATS, ArmConstants, Ops, jacobian_at, rigid_body_terms

__all__ = ['LawOutput', 'BacksteppingErrors', 'ControlLaw', 'backstepping',
           'backstepping_errors', 'robust_term', 'model_based_torque', 'nn_torque',
           'adaptation_matrix', 'adapted_norm', 'weight_norms', 'RunWeights', 'BatchWeights',
           'ModelBasedLaw', 'StateFeedbackLaw', 'OutputFeedbackLaw', 'make_law']

Pair = tuple[float, float]


def _pair(values) -> Pair:
    """A 2-vector (pair, list or (2,) array) as two floats."""
    a, b = values
    return float(a), float(b)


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


def robust_term(ops: Ops, params: RobustParams, j11, j12, j21, j22, z2_1, z2_2):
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


def model_based_torque(ops: Ops, arm: ArmConstants, k2_1, k2_2, q1, q2, v1, v2,
                       errors_1, errors_2, f1, f2):
    """Law (21): tau = -z1 - K2 z2 + J^T f + C(q, v) alpha1 + G(q) + M(q) alpha1',
    elementwise; ``errors_i`` is :func:`backstepping` of joint i.  Returns (tau_1, tau_2)."""
    z1a, al1, z2a, ald1 = errors_1
    z1b, al2, z2b, ald2 = errors_2
    m11, m12, m22, n1, n2 = rigid_body_terms(ops, arm, q1, q2, v1, v2, al1, al2, f1, f2)
    return (-z1a - k2_1 * z2a + (n1 + m11 * ald1 + m12 * ald2),
            -z1b - k2_2 * z2b + (n2 + m12 * ald1 + m22 * ald2))


def nn_torque(k2, z1, z2, robust, nn):
    """(23)/(42): tau_i = -z1_i - k2_i z2_i + robust_i + W_i^T S, elementwise [N m]."""
    return -z1 - k2 * z2 + robust + nn


# ---------------------------------------------------------------- the network's weights
def adaptation_matrix(decay1, decay2, batch: int | None = None) -> np.ndarray:
    """[[d_1, 0, -r_1], [0, d_2, -r_2]] of (25)/(43), (2, 3), or (B, 2, 3) for ``batch``
    = B, with ``decay_i`` = 1 - dt Gamma_i sigma_i (floats or (B,) arrays) and the column
    of the rates r_i = dt Gamma_i z2_i left at 0 (set each tick: ``m[..., i, 2] = -r_i``).
    Times [W_1; W_2; S] it gives the adapted weights, W_i <- d_i W_i - r_i S."""
    m = np.zeros((2, 3) if batch is None else (batch, 2, 3))
    m[..., 0, 0], m[..., 1, 1] = decay1, decay2
    return m


def adapted_norm(ops: Ops, ww, ws, ss, decay, rate_z2):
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


class RunWeights:
    """One run's W_1, W_2 and S(Z) as one stack [W_1; W_2; S], (3, l): S(Z) is written
    into its last row, one product of the stack with its transpose gives W_i^T S,
    ||W_i||^2 and S.S, one more the adapted weights (into a second stack, then swapped)."""

    def __init__(self, size: int):
        self._stack = np.zeros((3, size))
        self._spare = np.zeros_like(self._stack)
        self._step = adaptation_matrix(1.0, 1.0)

    @property
    def rows(self) -> np.ndarray:
        """W_hat as (2, l): row i is W_i (a view: writing to it sets the weights)."""
        return self._stack[:2]

    def set_decay(self, decay1: float, decay2: float) -> None:
        self._step = adaptation_matrix(decay1, decay2)

    def basis(self, network: RBFNetwork, z: tuple) -> None:
        """S(Z) of the 8 floats of Z, into the stack."""
        network.basis_values(z, out=self._stack[2])

    def gram(self) -> tuple:
        """(||W_1||^2, ||W_2||^2, W_1^T S, W_2^T S [N m], S.S), floats: a 3 x 3 Gram."""
        (ww1, _, ws1), (_, ww2, ws2), (_, _, ss) = self._stack.dot(self._stack.T).tolist()
        return ww1, ww2, ws1, ws2, ss

    def norms(self, update: bool, adapted1, adapted2, ww1: float, ww2: float) -> Pair:
        """||W_i|| after :meth:`adapt`: ``adapted_i`` if ``update``, else sqrt(W_i.W_i)."""
        return (adapted1, adapted2) if update else (math.sqrt(ww1), math.sqrt(ww2))

    def adapt(self, rate_z2_1: float, rate_z2_2: float, update: bool) -> None:
        """(25)/(43), explicit Euler, if ``update``: W_i <- d_i W_i - (dt Gamma_i z2_i) S."""
        if update:
            step = self._step
            step[0, 2], step[1, 2] = -rate_z2_1, -rate_z2_2
            step.dot(self._stack, out=self._spare[:2])
            self._stack, self._spare = self._spare, self._stack

    def project(self, bound: float, norm1: float, norm2: float) -> Pair:
        """||W_i|| after projection onto ||W_i|| <= bound."""
        if max(norm1, norm2) > bound:
            norm1, norm2 = weight_norms(self.rows, bound).tolist()
        return norm1, norm2


class BatchWeights:
    """B runs' weights (B, 2, l) and basis (B, l), with :class:`RunWeights`' methods on
    (B,) arrays.  Not one (B, 3, l) stack: in-place updates of its weight rows (strided
    by run) are slower than of a contiguous array, and B stacked matmuls would call BLAS
    B times, so the products are vecdot ufuncs and elementwise products."""

    def __init__(self, batch: int, size: int):
        self.rows = np.zeros((batch, 2, size))     # W_1, W_2 of each run
        self._basis = np.empty((batch, size))
        self._work = np.empty_like(self.rows)      # kept: a fresh one each tick page-faults
        self._step = adaptation_matrix(1.0, 1.0, batch)

    def set_decay(self, decay1: np.ndarray, decay2: np.ndarray) -> None:
        self._step = adaptation_matrix(decay1, decay2, len(self.rows))

    def basis(self, network: RBFNetwork, z: tuple) -> None:
        """S(Z) of the 8 (B,) arrays of Z."""
        network.basis(np.stack(z, axis=1), out=self._basis)

    def gram(self) -> tuple:
        weights, basis = self.rows, self._basis
        ww1, ww2 = np.vecdot(weights, weights).T
        ws1, ws2 = np.vecdot(weights, basis[:, None]).T
        return ww1, ww2, ws1, ws2, np.vecdot(basis, basis)

    def norms(self, update: np.ndarray, adapted1, adapted2, ww1, ww2) -> tuple:
        """:meth:`RunWeights.norms` per run (the roots only where some run did not adapt)."""
        if update.all():
            return adapted1, adapted2
        return np.where(update, adapted1, np.sqrt(ww1)), np.where(update, adapted2, np.sqrt(ww2))

    def adapt(self, rate_z2_1: np.ndarray, rate_z2_2: np.ndarray, update: np.ndarray) -> None:
        """:meth:`RunWeights.adapt` of the runs where ``update``, elementwise on the
        product's non-zero entries: W_i <- d_i W_i + (-r_i) S."""
        step, weights = self._step, self.rows
        step[:, 0, 2], step[:, 1, 2] = -rate_z2_1, -rate_z2_2
        np.multiply(step[:, :, 2:], self._basis[:, None], out=self._work)
        out = weights if update.all() else np.empty_like(weights)
        np.multiply(step[:, :, :2].diagonal(axis1=1, axis2=2)[..., None], weights, out=out)
        out += self._work
        if out is not weights:
            weights[update] = out[update]

    def project(self, bound: np.ndarray, norm1: np.ndarray, norm2: np.ndarray) -> tuple:
        """``bound`` (B, 1)."""
        if (norm1 > bound[:, 0]).any() or (norm2 > bound[:, 0]).any():
            norm1, norm2 = weight_norms(self.rows, bound).T
        return norm1, norm2


# ------------------------------------------------------------------------ the laws
class ControlLaw:
    """What the registry (rehab_config.registry) knows of a law, and its tick.

    A law declares, once: its ``label`` (legends, tables), its plot ``style`` (colour,
    matplotlib line style), what it reads (``uses_force``: the handle force;
    ``uses_velocity_estimate``: the observer's estimate instead of the measured
    velocity), the model of its gains (``Gains``: ``controller.gains.<profile>.<mode>``)
    and the float attributes that differ between runs (``per_run``).  It implements
    :meth:`from_config` and :meth:`step`; :meth:`update` (one run) and :meth:`batched`
    (B runs) are built from them.
    """

    label: ClassVar[str] = ''
    style: ClassVar[tuple] = (None, '-')
    uses_force: ClassVar[bool] = False
    uses_velocity_estimate: ClassVar[bool] = False
    Gains: ClassVar[type] = GainSet
    # it learns: ||W_i|| and W^T S (LawOutput.weight_norm, nn_torque_nm) are its own
    adapts: ClassVar[bool] = False
    # float attributes of one run's law that the batch stacks into (B,) arrays
    per_run: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_config(cls, cfg: StackConfig) -> ControlLaw:
        """The law of one run of ``cfg`` (its gains: ``cfg.gain_set``)."""
        raise NotImplementedError

    @abc.abstractmethod     # marks it only (no ABCMeta): a class without one has no batch
    def step(self, ops: Ops, t_s: float, dt_s: float, q: tuple, v: tuple, ref: tuple,
             force: tuple | None, adapt) -> LawOutput:
        """The tick, written once for one run and for B runs.

        Parameters
        ----------
        ops : Ops
            FLOATS (one run: every value below a float) or ARRAYS ((B,) arrays).
        t_s, dt_s : float
            Time of the sample and loop period [s].
        q, v : (x_1, x_2)
            Joint positions [rad] and velocities (measured or estimated) [rad/s].
        ref : ((q_d1, q_d2), (q_d1', q_d2'), (q_d1'', q_d2''))
            The reference [rad, rad/s, rad/s^2].
        force : (f_1, f_2) or None
            The handle force [N]; None unless ``uses_force``.
        adapt : bool or (B,) bool
            Whether a learning law may update its state this tick (where it is also
            finite); the batch passes False for a stopped or faulted run.

        Returns
        -------
        LawOutput
            Unsaturated torque [N m] and what went into it, as pairs.
        """
        raise NotImplementedError

    def update(self, t_s: float, position_rad, velocity_radps, ref: ReferenceSample,
               force_n, dt_s: float) -> LawOutput:
        """One run's tick: :meth:`step` on floats.  The 2-vectors may be pairs or (2,)
        arrays; ``force_n`` None unless the law uses the handle force."""
        # inline, not _pair: this runs every tick of a single run
        (q1, q2), (v1, v2) = position_rad, velocity_radps
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        return self.step(FLOATS, t_s, dt_s, (float(q1), float(q2)), (float(v1), float(v2)),
                         ((float(qd1), float(qd2)), (float(vd1), float(vd2)),
                          (float(ad1), float(ad2))),
                         None if force_n is None else _pair(force_n), True)

    @classmethod
    def batched(cls, laws: Sequence[ControlLaw]) -> ControlLaw:
        """B runs' laws (each from :meth:`from_config`) as one law on (B,) arrays, whose
        :meth:`step` takes ARRAYS: ``per_run`` attributes stacked, the rest shared.  A
        float attribute that differs between the runs but is not in ``per_run`` is a
        ValueError: the batch would run every run with run 0's value."""
        for name, value in vars(laws[0]).items():
            if name not in cls.per_run and isinstance(value, float) and any(
                    getattr(law, name) != value for law in laws[1:]):
                raise ValueError(f'{cls.__name__}.{name} differs between the runs of a batch '
                                 f'but is not one of its per_run attributes')
        batch = copy.copy(laws[0])
        for name in cls.per_run:
            setattr(batch, name, np.array([getattr(law, name) for law in laws], dtype=float))
        batch._batch_state(laws)
        return batch

    def _batch_state(self, laws: Sequence[ControlLaw]) -> None:
        """What else :meth:`batched` needs (state arrays, per-run models); nothing here."""


class ModelBasedLaw(ControlLaw):
    """Law (21) with the measured handle force and a model of the arm.

    The paper calls (21) the law that "requires the fully-known system dynamics".
    With ``mass_change`` given (time [s], link masses [kg]) the law switches to the
    changed model at that time, i.e. it knows the plant exactly; without it, it keeps
    the nominal Table 1 model (``controller.model_based_knows_mass_change``).
    """

    label = 'model-based (21)'
    style = ('#0072B2', '-')
    uses_force = True
    per_run = ('k11', 'k12', 'k21', 'k22')

    def __init__(self, gains: GainSet, nominal_robot: RobotParams,
                 mass_change: tuple[float, np.ndarray] | None = None):
        self.gains = gains
        self.arm = ArmConstants.of(nominal_robot)
        (self.k11, self.k12), (self.k21, self.k22) = _pair(gains.k1), _pair(gains.k2)
        self._change = (None if mass_change is None else
                        (mass_change[0], ArmConstants.of(nominal_robot.with_masses(
                            mass_change[1]))))

    @classmethod
    def from_config(cls, cfg: StackConfig) -> ModelBasedLaw:
        """Its mass change (of ``cfg.scenario``) only when the law is to know it."""
        change = None
        scenario = cfg.scenario
        if scenario.has_mass_change and cfg.controller.model_based_knows_mass_change:
            change = (scenario.mass_change_time_s, scenario.mass_change_link_mass_kg)
        return cls(cfg.gain_set, cfg.robot, change)

    def model_at(self, t_s: float) -> ArmConstants:
        """The model the law uses at ``t_s`` (the changed one from the change on)."""
        if self._change is not None and t_s >= self._change[0] - 1e-12:
            return self._change[1]
        return self.arm

    def _batch_state(self, laws: Sequence[ModelBasedLaw]) -> None:
        cache: dict[tuple, ArmConstants] = {}

        def model_at(t_s: float) -> ArmConstants:
            """The runs' models at t_s, stacked (cached per combination)."""
            models = [law.model_at(t_s) for law in laws]
            key = tuple(id(m) for m in models)
            stacked = cache.get(key)
            if stacked is None:
                stacked = cache[key] = ArmConstants.stacked(models)
            return stacked
        self.model_at = model_at

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        """Torque of law (21)."""
        (q1, q2), (v1, v2), (f1, f2) = q, v, force
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        e1 = backstepping(self.k11, q1, v1, qd1, vd1, ad1)
        e2 = backstepping(self.k12, q2, v2, qd2, vd2, ad2)
        torque = model_based_torque(ops, self.model_at(t_s), self.k21, self.k22, q1, q2, v1,
                                    v2, e1, e2, f1, f2)
        zero = (0.0 * e1[0], 0.0 * e2[0])        # 0.0, or (B,) zeros
        return LawOutput(torque, BacksteppingErrors(*zip(e1, e2, strict=True)), zero, zero,
                         zero)


class _AdaptiveNNLaw(ControlLaw):
    """Shared body of (23)+(25) and (42)+(43)."""

    use_robust_term = True
    adapts = True
    per_run = ('k11', 'k12', 'k21', 'k22', 'gamma1', 'gamma2', 'sigma1', 'sigma2')

    def __init__(self, gains: GainSet, params: ControllerParams, link_length_m: np.ndarray):
        self.gains = gains
        self.params = params
        nn = params.nn
        self.network = RBFNetwork.from_params(nn)
        self.weight_bound = float(nn.weight_bound)      # inf: no projection
        self._bound = None if math.isinf(self.weight_bound) else self.weight_bound
        self.store = RunWeights(self.network.size)
        (self.gamma1, self.gamma2), (self.sigma1, self.sigma2) = _pair(nn.gamma), \
            _pair(nn.sigma)
        self.l1, self.l2 = float(link_length_m[0]), float(link_length_m[1])
        (self.k11, self.k12), (self.k21, self.k22) = _pair(gains.k1), _pair(gains.k2)
        self._dt_s = None

    @classmethod
    def from_config(cls, cfg: StackConfig) -> _AdaptiveNNLaw:
        return cls(cfg.gain_set, cfg.controller, cfg.robot.link_length_m)

    def _batch_state(self, laws: Sequence[_AdaptiveNNLaw]) -> None:
        self.store = BatchWeights(len(laws), self.network.size)
        bound = np.array([law.weight_bound for law in laws])
        self._bound = None if np.all(np.isinf(bound)) else bound[:, None]   # (B, 1)
        self._dt_s = None

    @property
    def weight_rows(self) -> np.ndarray:
        """W_hat as (2, l), or (B, 2, l) batched: row i is W_i (a view)."""
        return self.store.rows

    @property
    def weights(self) -> np.ndarray:
        """W_hat as in the paper, (l, 2): column i is W_i (a view; one run)."""
        return self.weight_rows.T

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        """Torque of (23)/(42), then one explicit-Euler step of (25)/(43).

        A non-finite torque skips the adaptation, so one bad sample cannot poison the
        weights; ``force`` is unused.
        """
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._rate = (dt_s * self.gamma1, dt_s * self.gamma2)              # dt Gamma_i
            self._decay = (1.0 - dt_s * self.gamma1 * self.sigma1,            # 1 - dt Gamma_i
                           1.0 - dt_s * self.gamma2 * self.sigma2)            #   sigma_i
            self.store.set_decay(*self._decay)
        (q1, q2), (v1, v2) = q, v
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        z1a, al1, z2a, ald1 = backstepping(self.k11, q1, v1, qd1, vd1, ad1)
        z1b, al2, z2b, ald2 = backstepping(self.k12, q2, v2, qd2, vd2, ad2)
        store = self.store
        store.basis(self.network, (q1, q2, v1, v2, al1, al2, ald1, ald2))
        ww1, ww2, nn1, nn2, ss = store.gram()
        r1 = r2 = 0.0
        if self.use_robust_term:
            term1, term2 = robust_term(ops, self.params.robust,
                                       *jacobian_at(ops, self.l1, self.l2, q1, q2), z2a, z2b)
            r1, r2 = -term1, -term2
        t1, t2 = nn_torque(self.k21, z1a, z2a, r1, nn1), nn_torque(self.k22, z1b, z2b, r2, nn2)
        update = adapt & ops.isfinite(t1) & ops.isfinite(t2)
        (rate1, rate2), (decay1, decay2) = self._rate, self._decay
        rz1, rz2 = rate1 * z2a, rate2 * z2b
        # the new ||W_i|| from this tick's Gram entries, or the old one where not adapted
        norm1, norm2 = store.norms(update, adapted_norm(ops, ww1, nn1, ss, decay1, rz1),
                                   adapted_norm(ops, ww2, nn2, ss, decay2, rz2), ww1, ww2)
        store.adapt(rz1, rz2, update)
        if self._bound is not None:
            norm1, norm2 = store.project(self._bound, norm1, norm2)
        return LawOutput((t1, t2), BacksteppingErrors((z1a, z1b), (al1, al2), (z2a, z2b),
                                                      (ald1, ald2)),
                         (nn1, nn2), (r1, r2), (norm1, norm2))


class StateFeedbackLaw(_AdaptiveNNLaw):
    """(23) + (25): measured velocity, robust term against the user force."""

    label = 'NN state feedback (23)'
    style = ('#D55E00', (0, (5, 2)))


class OutputFeedbackLaw(_AdaptiveNNLaw):
    """(42) + (43): velocity from the high-gain observer, no robust term."""

    label = 'NN output feedback (42)'
    style = ('#009E73', (0, (6, 1.5, 1.5, 1.5)))
    uses_velocity_estimate = True
    use_robust_term = False


def make_law(cfg: StackConfig) -> ControlLaw:
    """The law ``cfg.run.mode`` names in the config's ``laws`` table, for one run."""
    return cfg.law.cls.from_config(cfg)
