"""Rigid-body dynamics of the 2-link arm, Eqs. (10) and (66)-(70) of the paper.

    M(q) q'' + C(q, q') q' + G(q) = tau - J(q)^T f

Conventions: q = [q1, q2] in rad (q2 relative to link 1), torques in N m, the user
force f = [fx, fy] in N acts at the end point.  Two departures from the printed
equations, both documented in README.md:

* l_ci (missing from Table 1) comes from ``RobotParams.com_fraction`` (default 1/2);
* link 1's gravity term uses l_c1, as the potential energy (64)/(65) implies, not
  the l_c2 printed in (65)/(66).

Every formula is written once, elementwise, per joint component: the same body runs
on plain floats (a single run: ``math`` functions, no numpy call per tick, whose cost
would be larger than the arithmetic) and on (B,) arrays (a batch of B runs: ``numpy``
functions).  Which of the two a :class:`TwoLinkArm` uses is its :class:`Ops`.

One convention for the whole numeric core: a kernel takes the math module, an
:class:`Ops`, as its first argument (``FLOATS`` or ``ARRAYS``), never chosen from the
type of its other arguments.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from rehab_config.schema import RobotParams

__all__ = ['Ops', 'FLOATS', 'ARRAYS', 'ArmConstants', 'jacobian_entries', 'jacobian_at',
           'rigid_body_terms', 'BASE_PARAMETERS', 'base_parameters', 'regressor',
           'rk4_step', 'TwoLinkArm']


def _sign(x: float) -> float:
    return 0.0 if x == 0.0 else math.copysign(1.0, x)


class Ops(NamedTuple):
    """The elementwise functions a kernel calls, for floats or for arrays."""

    sin: Callable
    cos: Callable
    sign: Callable
    minimum: Callable
    maximum: Callable
    where: Callable           # where(condition, a, b): a where condition holds, else b
    any: Callable             # any(condition) -> bool
    sqrt: Callable
    isfinite: Callable


FLOATS = Ops(math.sin, math.cos, _sign, min, max, lambda c, a, b: a if c else b, bool,
             math.sqrt, math.isfinite)
ARRAYS = Ops(np.sin, np.cos, np.sign, np.minimum, np.maximum, np.where,
             lambda c: bool(np.any(c)), np.sqrt, np.isfinite)


class ArmConstants(NamedTuple):
    """The constants of (66)-(70): floats, or (B,) arrays with one run per element."""

    a1: float       # M11 = a1 + 2 a2 cos q2,  M12 = a3 + a2 cos q2,  M22 = a3   (67) [kg m^2]
    a2: float
    a3: float
    g1: float       # G1 = g1 cos q1 + g2 cos(q1 + q2),  G2 = g2 cos(q1 + q2)     (66) [N m]
    g2: float
    l1: float       # link lengths [m]
    l2: float

    @classmethod
    def of(cls, robot: RobotParams) -> ArmConstants:
        m1, m2 = (float(v) for v in robot.link_mass_kg)
        l1, l2 = (float(v) for v in robot.link_length_m)
        lc1, lc2 = (float(v) for v in robot.com_length_m)
        i1, i2 = (float(v) for v in robot.inertia_kgm2)
        g = float(robot.gravity_mps2)
        return cls(m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2) + i1 + i2, m2 * l1 * lc2,
                   m2 * lc2 ** 2 + i2, (m1 * lc1 + m2 * l1) * g, m2 * lc2 * g, l1, l2)

    @classmethod
    def stacked(cls, constants: Sequence[ArmConstants]) -> ArmConstants:
        """One (B,) array per constant, element b from ``constants[b]``."""
        return cls(*(np.array(column) for column in zip(*constants, strict=True)))


def jacobian_entries(l1, l2, s1, c1, s12, c12):
    """J(q) of the end point (69)-(70), x' = J(q) q', as (j11, j12, j21, j22) [m/rad].

    From sin/cos of q1 and of q1 + q2 (floats or arrays, elementwise)."""
    return (-(l1 * s1 + l2 * s12), -l2 * s12, l1 * c1 + l2 * c12, l2 * c12)


def jacobian_at(ops: Ops, l1, l2, q1, q2):
    """:func:`jacobian_entries` at the joint positions q1, q2 [rad] (floats or arrays)."""
    q12 = q1 + q2
    return jacobian_entries(l1, l2, ops.sin(q1), ops.cos(q1), ops.sin(q12), ops.cos(q12))


def rigid_body_terms(ops: Ops, k: ArmConstants, q1, q2, v1, v2, x1, x2, f1, f2):
    """M(q) and  n = C(q, v) x + G(q) + J(q)^T f,  elementwise.

    With x = v this is what (10) moves to the right-hand side; the model-based law (21)
    takes x = alpha1.  C is the factorisation of (68) for which M' - 2C is
    skew-symmetric: C = [[-h v2, -h (v1 + v2)], [h v1, 0]], h = a2 sin q2.

    Returns
    -------
    (m11, m12, m22, n1, n2)
        M entries [kg m^2] and n [N m].
    """
    a1, a2, a3, g1, g2, l1, l2 = k
    sin, cos = ops.sin, ops.cos
    q12 = q1 + q2
    c1, c2, c12 = cos(q1), cos(q2), cos(q12)
    j11, j12, j21, j22 = jacobian_entries(l1, l2, sin(q1), c1, sin(q12), c12)
    h = a2 * sin(q2)
    gravity2 = g2 * c12
    n1 = -h * v2 * x1 - h * (v1 + v2) * x2 + (g1 * c1 + gravity2) + (j11 * f1 + j21 * f2)
    n2 = h * v1 * x1 + gravity2 + (j12 * f1 + j22 * f2)
    return a1 + 2.0 * a2 * c2, a3 + a2 * c2, a3, n1, n2


# the dynamics are linear in these five constants of ArmConstants (its first five)
BASE_PARAMETERS = ('a1', 'a2', 'a3', 'g1', 'g2')   # [kg m^2] x 3, [N m] x 2


def base_parameters(k: ArmConstants) -> tuple:
    """theta = (a1, a2, a3, g1, g2) of :func:`regressor` ([kg m^2] x 3, [N m] x 2)."""
    return k.a1, k.a2, k.a3, k.g1, k.g2


def regressor(ops: Ops, q1, q2, v1, v2, x1, x2, b1, b2):
    """Y(q, v, x, b) with  Y theta = M(q) b + C(q, v) x + G(q),  theta = base_parameters,
    elementwise: (10)'s left-hand side (no force) is linear in the five constants of
    (66)-(67).  The columns are the coefficients of a1, a2, a3, g1, g2 in
    :func:`rigid_body_terms` (tests/test_dynamics.py holds the two equal).

    q [rad], v [rad/s], x [rad/s] (what C multiplies), b [rad/s^2] (what M multiplies).

    Returns
    -------
    ((y11, .., y15), (y21, .., y25))
        Row i: joint i's coefficients [rad/s^2 for a_j; 1 for g_j].
    """
    s2, c2 = ops.sin(q2), ops.cos(q2)
    c1, c12 = ops.cos(q1), ops.cos(q1 + q2)
    zero = 0.0 * c1                       # 0.0, or (B,) zeros
    return ((b1, c2 * (2.0 * b1 + b2) - s2 * (v2 * x1 + (v1 + v2) * x2), b2, c1, c12),
            (zero, c2 * b1 + s2 * v1 * x1, b1 + b2, zero, c12))


def rk4_step(acceleration, state, dt_s, tau1, tau2, f1, f2):
    """One classic RK4 step of (11)-(12) with torque and force held constant.

    Parameters
    ----------
    acceleration : callable
        (q1, q2, dq1, dq2, tau1, tau2, f1, f2) -> (q1'', q2'').
    state : (q1, q2, dq1, dq2)
        At the start of the step [rad, rad/s]; floats or (B,) arrays.
    dt_s : float or (B,) array
        Step length [s].
    tau1, tau2, f1, f2
        Joint torques [N m] and end-point force [N] over the step.

    Returns
    -------
    (q1, q2, dq1, dq2) at the end of the step.
    """
    q1, q2, v1, v2 = state
    a1, a2 = acceleration(q1, q2, v1, v2, tau1, tau2, f1, f2)
    h2 = 0.5 * dt_s
    k2q1, k2q2 = v1 + h2 * a1, v2 + h2 * a2
    b1, b2 = acceleration(q1 + h2 * v1, q2 + h2 * v2, k2q1, k2q2, tau1, tau2, f1, f2)
    k3q1, k3q2 = v1 + h2 * b1, v2 + h2 * b2
    c1, c2 = acceleration(q1 + h2 * k2q1, q2 + h2 * k2q2, k3q1, k3q2, tau1, tau2, f1, f2)
    k4q1, k4q2 = v1 + dt_s * c1, v2 + dt_s * c2
    d1, d2 = acceleration(q1 + dt_s * k3q1, q2 + dt_s * k3q2, k4q1, k4q2, tau1, tau2, f1, f2)
    s = dt_s / 6.0
    return (q1 + s * (v1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1),
            q2 + s * (v2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2),
            v1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            v2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2))


class TwoLinkArm:
    """Dynamics of one parameter set (floats), or of B sets (:meth:`stacked`, arrays).

    Immutable; build a new one when masses change.  The matrix methods take ``q`` (2,)
    joint positions [rad] and, where they need it, ``dq`` (2,) joint velocities
    [rad/s], as array_like (single parameter set only).
    """

    def __init__(self, robot: RobotParams | None, constants: ArmConstants | None = None,
                 ops: Ops = FLOATS):
        """
        Parameters
        ----------
        robot : RobotParams
            Link masses [kg], lengths [m], centre-of-mass fractions, inertia
            coefficients and gravity [m/s^2], each (2,) in joint order.  None with
            ``constants`` given (:meth:`stacked`).
        """
        self.robot = robot
        self.constants = ArmConstants.of(robot) if constants is None else constants
        self.ops = ops
        self.l1, self.l2 = self.constants.l1, self.constants.l2
        self._acceleration = self.acceleration     # bound once: RK4 calls it 4 times a step
        # (lower 1, upper 1, lower 2, upper 2) [rad] beyond which _contact_torques acts
        # (an arm with end stops); None: no end stops
        self._range = None
        self._any = ops.any

    @classmethod
    def stacked(cls, arms: Sequence[TwoLinkArm], **kwargs) -> TwoLinkArm:
        """B arms as one, on (B,) arrays (element b is ``arms[b]``)."""
        return cls(None, constants=ArmConstants.stacked([a.constants for a in arms]), ops=ARRAYS,
                   **kwargs)

    # ---------------------------------------------------------------- matrices
    def _terms(self, q, dq=(0.0, 0.0), x=(0.0, 0.0), f=(0.0, 0.0)):
        return rigid_body_terms(self.ops, self.constants, float(q[0]), float(q[1]),
                                float(dq[0]), float(dq[1]), float(x[0]), float(x[1]),
                                float(f[0]), float(f[1]))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of (67): (2, 2) [kg m^2], symmetric positive definite."""
        m11, m12, m22, _, _ = self._terms(q)
        return np.array([[m11, m12], [m12, m22]])

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q') of (68): (2, 2) [kg m^2/s]; C(q, q') q' is in N m.  Column i is
        C e_i, without gravity (n at x = e_i less n at x = 0, both from one formula)."""
        *_, g1, g2 = self._terms(q)
        columns = [self._terms(q, dq, e)[3:] for e in ((1.0, 0.0), (0.0, 1.0))]
        return np.array([[columns[0][0] - g1, columns[1][0] - g1],
                         [columns[0][1] - g2, columns[1][1] - g2]])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) of (66), with l_c1 in link 1's term: (2,) [N m]."""
        return np.array(self._terms(q)[3:])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) of the end point (69)-(70): (2, 2) [m/rad]; J^T f maps an end-point
        force f [N] to joint torques [N m]."""
        j11, j12, j21, j22 = jacobian_at(self.ops, self.l1, self.l2, float(q[0]),
                                         float(q[1]))
        return np.array([[j11, j12], [j21, j22]])

    def mass_matrix_derivative(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """dM/dt along q' (2, 2) [kg m^2/s]; used to check Property 2 (M' - 2C skew)."""
        d = -self.constants.a2 * math.sin(q[1]) * dq[1]
        return np.array([[2.0 * d, d], [d, 0.0]])

    # ---------------------------------------------------------------- the step
    def acceleration(self, q1, q2, dq1, dq2, tau1, tau2, f1, f2):
        """q'' = M^-1 (tau - J^T f - C q' - G) of (10), elementwise.

        Parameters
        ----------
        q1, q2 : float or (B,) array
            Joint positions [rad].
        dq1, dq2 : float or (B,) array
            Joint velocities [rad/s].
        tau1, tau2 : float or (B,) array
            Joint torques [N m].
        f1, f2 : float or (B,) array
            End-point force of the user [N].

        Returns
        -------
        (q1'', q2'')
            Joint accelerations [rad/s^2].
        """
        if self._range is not None:
            # inline, not a kernel call: this runs four times per RK4 step
            lo1, hi1, lo2, hi2 = self._range
            if self._any((q1 < lo1) | (q1 > hi1) | (q2 < lo2) | (q2 > hi2)):
                tau1, tau2 = self._contact_torques(q1, q2, dq1, dq2, tau1, tau2)
        m11, m12, m22, n1, n2 = rigid_body_terms(self.ops, self.constants, q1, q2, dq1, dq2,
                                                 dq1, dq2, f1, f2)
        r1, r2 = tau1 - n1, tau2 - n2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def _contact_torques(self, q1, q2, dq1, dq2, tau1, tau2):
        """The torques with the end stops' contact added (rehab_plant.end_stops)."""
        raise NotImplementedError('an arm without end stops has no contact')

    def rk4_step(self, state, dt_s, tau1, tau2, f1, f2):
        """:func:`rk4_step` of this arm's :meth:`acceleration`: (q1, q2, dq1, dq2) at
        the end of a ``dt_s`` step with torque and force held."""
        return rk4_step(self._acceleration, state, dt_s, tau1, tau2, f1, f2)
