"""High-gain observer (40)-(41), one per joint, discretized so it is stable at 1 kHz.

Per joint i, with state pi = [pi_1, pi_2] and the measured position x1:

    eps pi_1' = pi_2
    eps pi_2' = -lambda1_i pi_2 - pi_1 + x1        x2_hat = pi_2 / eps      (51)

i.e. pi' = A pi + B x1 with A = [[0, 1/eps], [-1/eps, -lambda1/eps]], B = [0, 1/eps].
With eps = 1e-3 and lambda1 = 4 the poles are -268 and -3732 rad/s, so forward Euler
at h = 1 ms has |1 + h lambda| = 2.73 and diverges.  The observer is linear in x1,
so we discretize it exactly with a matrix exponential.  What remains a choice is
how the samples are assumed to move between sampling instants:

* ``zoh_newest`` (default): x1 is taken to equal the newest sample over the interval
  that ends at it, pi_k = Phi pi_{k-1} + Gamma1 x1_k.  The estimate at t_k then uses
  x1_k itself, which is what a controller does when it updates its observer on
  arrival of each sample.  This is the only variant under which the paper's
  output-feedback gains are stable in a 1 kHz loop (docs/reference/clocks.md,
  "Observer discretization").
* ``zoh_previous``: the classic causal hold, x1 = x1_{k-1} on [t_{k-1}, t_k):
  pi_k = Phi pi_{k-1} + Gamma1 x1_{k-1} (one sample older).
* ``foh``: x1 linear between samples:
  pi_k = Phi pi_{k-1} + Gamma1 x1_{k-1} + Gamma2 (x1_k - x1_{k-1}).
* ``euler``: pi_k = (I + h A) pi_{k-1} + h B x1_{k-1}; unstable, kept to show it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_config.schema import ObserverParams

__all__ = ['DISCRETIZATIONS', 'HighGainObserver', 'ObserverCoefficients', 'observer_step',
           'observer_matrices', 'discretize']

DISCRETIZATIONS = ('zoh_newest', 'zoh_previous', 'foh', 'euler')


def observer_matrices(epsilon: float, lambda1: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous matrices of one joint's observer, pi' = A pi + B x1.

    Parameters
    ----------
    epsilon : float
        Small positive design constant eps of (40)-(41).
    lambda1 : float
        lambda_bar_1 of the joint.

    Returns
    -------
    a : (2, 2) ndarray
        A [1/s].
    b : (2,) ndarray
        B [1/s].
    """
    a = np.array([[0.0, 1.0 / epsilon], [-1.0 / epsilon, -lambda1 / epsilon]])
    b = np.array([0.0, 1.0 / epsilon])
    return a, b


def expm(m: np.ndarray) -> np.ndarray:
    """e^M of a small square matrix: scaling and squaring with a Taylor series.

    Used once per observer at start-up, instead of scipy.linalg.expm: importing
    scipy.linalg cost ~0.15 s of every offline process's start-up (python -X importtime).
    With ||M / 2^s||_inf <= 1/2 the 20-term Taylor remainder is below 1e-25 relative,
    and the squarings keep the error at a few ulp of the largest entry
    (tests/test_observer.py checks Phi and Gamma against the hand-derived exponential).
    """
    m = np.asarray(m, dtype=float)
    norm = float(np.max(np.sum(np.abs(m), axis=1))) if m.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    a = m / 2.0 ** squarings
    term = np.eye(len(m))
    out = term.copy()
    for k in range(1, 21):
        term = term @ a / k
        out += term
    for _ in range(squarings):
        out = out @ out
    return out


def discretize(a: np.ndarray, b: np.ndarray, dt_s: float, method: str
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact (or Euler) discretization of pi' = A pi + B x1 at step ``dt_s``.

    Parameters
    ----------
    a : (2, 2) ndarray
        A [1/s].
    b : (2,) ndarray
        B [1/s].
    dt_s : float
        Sampling period [s].
    method : {'zoh_newest', 'zoh_previous', 'foh', 'euler'}
        How x1 moves between samples (module docstring).

    Returns
    -------
    phi : (2, 2) ndarray
        State transition over one period.
    gamma1 : (2,) ndarray
        Response to x1 held constant over the period.
    gamma2 : (2,) ndarray
        Response to x1 rising linearly by 1 over the period (zeros unless ``foh``).
    """
    if method == 'euler':
        return np.eye(2) + dt_s * a, dt_s * b, np.zeros(2)
    # Van Loan: expm of [[A, B, 0], [0, 0, 1/h], [0, 0, 0]] * h gives Phi, the
    # integral of e^{A s} B (Gamma1) and the ramp response (Gamma2) in one go.
    block = np.zeros((4, 4))
    block[:2, :2] = a * dt_s
    block[:2, 2] = b * dt_s
    block[2, 3] = 1.0
    e = expm(block)
    phi, gamma1, gamma2 = e[:2, :2], e[:2, 2], e[:2, 3]
    if method in ('zoh_newest', 'zoh_previous'):
        return phi, gamma1, np.zeros(2)
    if method == 'foh':
        return phi, gamma1, gamma2
    raise ValueError(f'discretization: expected one of {DISCRETIZATIONS}, got {method!r}')


class ObserverCoefficients(NamedTuple):
    """Phi, Gamma1 and Gamma2 of :func:`discretize` entry by entry: floats (one joint),
    or (2,) arrays (both joints, for a (B, 2) batch), and the hold of the input."""

    p11: float
    p12: float
    p21: float
    p22: float
    g11: float      # Gamma1
    g12: float
    g21: float      # Gamma2
    g22: float
    hold_newest: bool   # zoh_newest: the input over the interval is its newest sample


def observer_step(c: ObserverCoefficients, pi1, pi2, previous, x1):
    """pi_k from pi_{k-1} = (pi1, pi2) and the samples x1_{k-1} (``previous``) and x1_k,
    elementwise (floats of one joint, or (B, 2) arrays with (2,) coefficients).

    Returns
    -------
    (pi1, pi2)
        The new state; x2_hat = pi2 / eps.
    """
    u = x1 if c.hold_newest else previous
    du = x1 - previous
    return (c.p11 * pi1 + c.p12 * pi2 + c.g11 * u + c.g21 * du,
            c.p21 * pi1 + c.p22 * pi2 + c.g12 * u + c.g22 * du)


class HighGainObserver:
    """Both joints' observers.  Call :meth:`update` once per sample, in order."""

    @classmethod
    def from_config(cls, cfg) -> HighGainObserver:
        """The observer of a StackConfig (``observer`` section, 1/``rate_hz``)."""
        return cls(cfg.observer, cfg.dt_s)

    def __init__(self, params: ObserverParams, dt_s: float):
        """
        Parameters
        ----------
        params : ObserverParams
            eps, lambda_bar_1 (2,) and the discretization.
        dt_s : float
            Sampling period [s].
        """
        self.params = params
        self.epsilon = params.epsilon
        self.dt_s = dt_s
        hold_newest = params.discretization == 'zoh_newest'
        joints = []
        for lam in params.lambda1:
            a, b = observer_matrices(params.epsilon, float(lam))
            phi, g1, g2 = discretize(a, b, dt_s, params.discretization)
            joints.append(ObserverCoefficients(*phi.ravel().tolist(), *g1.tolist(),
                                               *g2.tolist(), hold_newest))
        #: the coefficients of joint 1 and joint 2 (floats)
        self.joint_coefficients: tuple[ObserverCoefficients, ...] = tuple(joints)
        self.reset()

    @property
    def coefficients(self) -> ObserverCoefficients:
        """Both joints' coefficients as (2,) arrays (for (B, 2) states)."""
        a, b = self.joint_coefficients
        return ObserverCoefficients(*(np.array((x, y)) for x, y in zip(a[:8], b[:8],
                                                                        strict=True)),
                                    a.hold_newest)

    def reset(self, position_rad: np.ndarray | None = None) -> None:
        """Restart the observer.

        Parameters
        ----------
        position_rad : (2,) ndarray, optional
            Without it, pi_1 = pi_2 = 0 (the paper's initial condition, right for an
            arm that starts at x1 = 0).  With the measured position x1 [rad], the
            observer restarts at its equilibrium for an arm at rest there, pi_1 = x1,
            pi_2 = 0: restarted at zero mid-run, the high-gain observer peaks (a
            0.1 rad offset gives |x2_hat| of tens of rad/s, which trips the velocity
            limit although the arm hardly moves).
        """
        # pi[joint] = (pi_1, pi_2), plain floats (updated every tick; the pi property
        # gives the (2, 2) array)
        q1, q2 = (0.0, 0.0) if position_rad is None else (float(position_rad[0]),
                                                          float(position_rad[1]))
        self._pi = [(q1, 0.0), (q2, 0.0)]
        self._previous_position: tuple[float, float] | None = None

    @property
    def pi(self) -> np.ndarray:
        """The state, (2, 2): row j is (pi_1, pi_2) of joint j (a copy; assign to set)."""
        return np.array(self._pi)

    @pi.setter
    def pi(self, value) -> None:
        (a, b), (c, d) = np.asarray(value, dtype=float).tolist()
        self._pi = [(a, b), (c, d)]

    @property
    def velocity_radps(self) -> np.ndarray:
        """x2_hat = pi_2 / eps, (2,) [rad/s]."""
        return self.pi[:, 1] / self.epsilon

    @property
    def position_rad(self) -> np.ndarray:
        """pi_1, the observer's filtered position, (2,) [rad]."""
        return self.pi[:, 0]

    def update_over_gap(self, position_rad: np.ndarray, steps: int) -> np.ndarray:
        """Take a sample that comes ``steps`` ticks after the previous one (the samples
        between were lost) and return the velocity estimate at its tick.

        The lost samples are taken on the straight line from the previous sample to
        this one.  Holding this one over the gap instead would show the observer a
        step of the distance travelled, and a high-gain observer peaks on a step (a
        0.1 rad step: |x2_hat| of tens of rad/s).  ``steps`` = 1 is :meth:`update`.

        Parameters
        ----------
        position_rad : (2,) ndarray
            Measured joint positions x1_k [rad].
        steps : int
            Ticks since the previous sample, >= 1.

        Returns
        -------
        (2,) ndarray
            x2_hat(t_k) [rad/s].
        """
        if self._previous_position is not None:
            previous = np.array(self._previous_position)
            for i in range(1, steps):
                self.update(previous + (position_rad - previous) * (i / steps))
        return self.update(position_rad)

    def update(self, position_rad: np.ndarray) -> np.ndarray:
        """Take the sample x1_k and return the velocity estimate at t_k.

        The first sample only initialises the input history: at t_0 the state is
        still the initial condition.

        Parameters
        ----------
        position_rad : (2,) ndarray
            Measured joint positions x1_k [rad].

        Returns
        -------
        (2,) ndarray
            x2_hat(t_k) = pi_2 / eps [rad/s].
        """
        return np.array(self.update_values(float(position_rad[0]), float(position_rad[1])))

    def update_values(self, x1_1: float, x1_2: float) -> tuple[float, float]:
        """:meth:`update` on plain floats: the sample (x1_1, x1_2) [rad] in, x2_hat
        (float, float) [rad/s] out."""
        previous = self._previous_position
        if previous is not None:
            pi, (c1, c2) = self._pi, self.joint_coefficients
            pi[0] = observer_step(c1, *pi[0], previous[0], x1_1)
            pi[1] = observer_step(c2, *pi[1], previous[1], x1_2)
        self._previous_position = (x1_1, x1_2)
        (_, x2_1), (_, x2_2) = self._pi
        return x2_1 / self.epsilon, x2_2 / self.epsilon
