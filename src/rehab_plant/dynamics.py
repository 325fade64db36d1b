"""Rigid-body dynamics of the 2-link arm, Eqs. (10) and (66)-(70) of the paper.

    M(q) q'' + C(q, q') q' + G(q) = tau - J(q)^T f

Conventions: q = [q1, q2] in rad (q2 relative to link 1), torques in N m, the user
force f = [fx, fy] in N acts at the end point.  Two departures from the printed
equations, both documented in README.md:

* l_ci (missing from Table 1) comes from ``RobotParams.com_fraction`` (default 1/2);
* link 1's gravity term uses l_c1, as the potential energy (64)/(65) implies, not
  the l_c2 printed in (65)/(66).

The scalar functions are written out on floats because the 1 kHz loop evaluates
them four times per RK4 step and numpy's per-call cost would dominate.
"""
from __future__ import annotations

import math

import numpy as np

from rehab_config.schema import RobotParams

__all__ = ['TwoLinkArm']


class TwoLinkArm:
    """Dynamics of one parameter set.  Immutable; build a new one when masses change.

    The matrix methods take ``q`` (2,) joint positions [rad] and, where they need
    it, ``dq`` (2,) joint velocities [rad/s], as array_like.
    """

    def __init__(self, robot: RobotParams):
        """
        Parameters
        ----------
        robot : RobotParams
            Link masses [kg], lengths [m], centre-of-mass fractions, inertia
            coefficients and gravity [m/s^2], each (2,) in joint order.
        """
        m1, m2 = (float(v) for v in robot.link_mass_kg)
        l1, l2 = (float(v) for v in robot.link_length_m)
        lc1, lc2 = (float(v) for v in robot.com_length_m)
        i1, i2 = (float(v) for v in robot.inertia_kgm2)
        g = float(robot.gravity_mps2)
        self.robot = robot
        self.l1, self.l2 = l1, l2
        # M11 = a1 + 2 a2 cos q2,  M12 = a3 + a2 cos q2,  M22 = a3          (67)
        self._a1 = m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2) + i1 + i2
        self._a2 = m2 * l1 * lc2
        self._a3 = m2 * lc2 ** 2 + i2
        # G1 = g1 cos q1 + g2 cos(q1 + q2),  G2 = g2 cos(q1 + q2)            (66)
        self._g1 = (m1 * lc1 + m2 * l1) * g
        self._g2 = m2 * lc2 * g

    # ---------------------------------------------------------------- matrices
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of (67).

        Returns
        -------
        (2, 2) ndarray
            Inertia matrix [kg m^2], symmetric positive definite.
        """
        c2 = math.cos(q[1])
        m12 = self._a3 + self._a2 * c2
        return np.array([[self._a1 + 2.0 * self._a2 * c2, m12], [m12, self._a3]])

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q'), the factorisation of (68) for which M' - 2C is skew-symmetric.

        Returns
        -------
        (2, 2) ndarray
            Coriolis and centrifugal matrix [kg m^2/s]; C(q, q') q' is in N m.
        """
        h = self._a2 * math.sin(q[1])
        return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) of (66), with l_c1 in link 1's term.

        Returns
        -------
        (2,) ndarray
            Gravity torques [N m].
        """
        c12 = math.cos(q[0] + q[1])
        return np.array([self._g1 * math.cos(q[0]) + self._g2 * c12, self._g2 * c12])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) of the end point (69)-(70): x' = J(q) q'.

        Returns
        -------
        (2, 2) ndarray
            Jacobian [m/rad]; J^T f maps an end-point force f [N] to joint torques [N m].
        """
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        return np.array([[-(self.l1 * s1 + self.l2 * s12), -self.l2 * s12],
                         [self.l1 * c1 + self.l2 * c12, self.l2 * c12]])

    def mass_matrix_derivative(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """dM/dt along q'; used to check Property 2 (M' - 2C skew-symmetric).

        Returns
        -------
        (2, 2) ndarray
            Time derivative of M(q) [kg m^2/s].
        """
        d = -self._a2 * math.sin(q[1]) * dq[1]
        return np.array([[2.0 * d, d], [d, 0.0]])

    # ---------------------------------------------------------------- fast path
    def acceleration(self, q1: float, q2: float, dq1: float, dq2: float,
                     tau1: float, tau2: float, f1: float, f2: float) -> tuple[float, float]:
        """q'' = M^-1 (tau - J^T f - C q' - G) of (10), on plain floats.

        Parameters
        ----------
        q1, q2 : float
            Joint positions [rad].
        dq1, dq2 : float
            Joint velocities [rad/s].
        tau1, tau2 : float
            Joint torques [N m].
        f1, f2 : float
            End-point force of the user [N].

        Returns
        -------
        (float, float)
            Joint accelerations [rad/s^2].
        """
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        m11 = self._a1 + 2.0 * self._a2 * c2
        m12 = self._a3 + self._a2 * c2
        m22 = self._a3
        h = self._a2 * s2
        # C q'
        cq1 = -h * dq2 * dq1 - h * (dq1 + dq2) * dq2
        cq2 = h * dq1 * dq1
        g1 = self._g1 * c1 + self._g2 * c12
        g2 = self._g2 * c12
        # J^T f
        j11 = -(self.l1 * s1 + self.l2 * s12)
        j12 = -self.l2 * s12
        j21 = self.l1 * c1 + self.l2 * c12
        j22 = self.l2 * c12
        jtf1 = j11 * f1 + j21 * f2
        jtf2 = j12 * f1 + j22 * f2
        r1 = tau1 - jtf1 - cq1 - g1
        r2 = tau2 - jtf2 - cq2 - g2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def rk4_step(self, state: tuple[float, float, float, float], dt_s: float,
                 tau1: float, tau2: float, f1: float, f2: float
                 ) -> tuple[float, float, float, float]:
        """One classic RK4 step of (11)-(12) with torque and force held constant.

        Parameters
        ----------
        state : (float, float, float, float)
            (q1, q2, dq1, dq2) at the start of the step [rad, rad/s].
        dt_s : float
            Step length [s].
        tau1, tau2 : float
            Joint torques over the step [N m].
        f1, f2 : float
            End-point force over the step [N].

        Returns
        -------
        (float, float, float, float)
            (q1, q2, dq1, dq2) at the end of the step [rad, rad/s].
        """
        acc = self.acceleration
        q1, q2, v1, v2 = state
        a1, a2 = acc(q1, q2, v1, v2, tau1, tau2, f1, f2)
        h2 = 0.5 * dt_s
        k2q1, k2q2 = v1 + h2 * a1, v2 + h2 * a2
        b1, b2 = acc(q1 + h2 * v1, q2 + h2 * v2, k2q1, k2q2, tau1, tau2, f1, f2)
        k3q1, k3q2 = v1 + h2 * b1, v2 + h2 * b2
        c1, c2 = acc(q1 + h2 * k2q1, q2 + h2 * k2q2, k3q1, k3q2, tau1, tau2, f1, f2)
        k4q1, k4q2 = v1 + dt_s * c1, v2 + dt_s * c2
        d1, d2 = acc(q1 + dt_s * k3q1, q2 + dt_s * k3q2, k4q1, k4q2, tau1, tau2, f1, f2)
        s = dt_s / 6.0
        return (q1 + s * (v1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1),
                q2 + s * (v2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2),
                v1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
                v2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2))
