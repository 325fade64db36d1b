"""Desired joint trajectories q_d(t) with analytic derivatives (Section 4)."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_config.schema import Scenario
from rehab_plant.dynamics import FLOATS, Ops

__all__ = ['ReferenceSample', 'Reference', 'circle_point']


class ReferenceSample(NamedTuple):
    """q_d(t) and its derivatives, each a 2-vector: a pair of floats in the offline loop
    and the controller node (their horizon is held as pairs), a (2,) array from
    :meth:`Reference.sample` and during a re-entry (rehab_controller.reentry)."""

    position_rad: tuple[float, float] | np.ndarray        # q_d [rad]
    velocity_radps: tuple[float, float] | np.ndarray      # q_d' [rad/s]
    acceleration_radps2: tuple[float, float] | np.ndarray  # q_d'' [rad/s^2]


def circle_point(ops: Ops, amplitude, frequency, phase, offset, t_s):
    """q_d = offset + A sin(w t + phase) of one joint and its analytic derivatives,
    elementwise (``t_s`` a float with FLOATS, or an array with ARRAYS).

    Returns
    -------
    (q_d [rad], q_d' [rad/s], q_d'' [rad/s^2])
    """
    arg = frequency * t_s + phase
    s, c = ops.sin(arg), ops.cos(arg)
    return (offset + amplitude * s, amplitude * frequency * c,
            -amplitude * frequency * frequency * s)


class Reference:
    """circle: q_d = offset + A sin(w t + phase);  step: q_d = offset for t >= 0."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        # Plain floats: this runs every tick and numpy's per-call cost dominates.
        self._amplitude = tuple(float(v) for v in scenario.amplitude_rad)
        self._phase = tuple(float(v) for v in scenario.phase_rad)
        self._offset = tuple(float(v) for v in scenario.offset_rad)

    def sample(self, t_s: float) -> ReferenceSample:
        """q_d and its analytic derivatives at ``t_s``.

        Parameters
        ----------
        t_s : float
            Time [s].

        Returns
        -------
        ReferenceSample
            q_d (2,) [rad], q_d' (2,) [rad/s], q_d'' (2,) [rad/s^2].
        """
        q, dq, ddq = self.sample_values(t_s)
        return ReferenceSample(np.array(q), np.array(dq), np.array(ddq))

    def sample_values(self, t_s: float) -> tuple[tuple[float, float], ...]:
        """:meth:`sample` as plain floats, ((q1, q2), (dq1, dq2), (ddq1, ddq2)): the
        horizon of 100 points is encoded from these without building arrays."""
        s = self.scenario
        if s.reference == 'step':
            return self._offset, (0.0, 0.0), (0.0, 0.0)
        w = s.frequency_radps
        (a1, a2), (p1, p2), (o1, o2) = self._amplitude, self._phase, self._offset
        q1, v1, acc1 = circle_point(FLOATS, a1, w, p1, o1, t_s)
        q2, v2, acc2 = circle_point(FLOATS, a2, w, p2, o2, t_s)
        return (q1, q2), (v1, v2), (acc1, acc2)

    def period_s(self) -> float:
        """Period of the reference [s]; inf for a step."""
        w = self.scenario.frequency_radps
        return math.inf if w == 0.0 else 2.0 * math.pi / w
