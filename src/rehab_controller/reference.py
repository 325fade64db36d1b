"""Desired joint trajectories q_d(t) with analytic derivatives (Section 4)."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_msgs_py.config import Scenario

__all__ = ['ReferenceSample', 'Reference']


class ReferenceSample(NamedTuple):
    position_rad: np.ndarray        # q_d (2,)
    velocity_radps: np.ndarray      # q_d' (2,)
    acceleration_radps2: np.ndarray  # q_d'' (2,)


class Reference:
    """circle: q_d = offset + A sin(w t + phase);  step: q_d = offset for t >= 0."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario

    def sample(self, t_s: float) -> ReferenceSample:
        s = self.scenario
        if s.reference == 'step':
            zero = np.zeros(2)
            return ReferenceSample(np.array(s.offset_rad, dtype=float), zero, zero.copy())
        w = s.frequency_radps
        angle = w * t_s + s.phase_rad
        sin, cos = np.sin(angle), np.cos(angle)
        return ReferenceSample(s.offset_rad + s.amplitude_rad * sin,
                               s.amplitude_rad * w * cos,
                               -s.amplitude_rad * w * w * sin)

    def period_s(self) -> float:
        w = self.scenario.frequency_radps
        return math.inf if w == 0.0 else 2.0 * math.pi / w
