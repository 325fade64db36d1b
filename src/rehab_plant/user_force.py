"""The user's force on the handle, f(t) of Section 4, with seeded Gaussian noise."""
from __future__ import annotations

import math

import numpy as np

from rehab_msgs_py.config import UserForceParams

__all__ = ['UserForce']


class UserForce:
    """f(t_k) = bias + a_s sin(w t_k) + a_c cos(w t_k) + d_k, one d_k per tick [N].

    The same draw d_k enters both components, as the paper writes ``d(t)`` in both.
    The force is held over the tick [t_k, t_k+1) like the torque, so the force a
    force sensor reports at t_k is exactly the force that acts until t_k+1.
    """

    def __init__(self, params: UserForceParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng

    def sample(self, t_s: float) -> np.ndarray:
        """Force (2,) [N] acting over the tick that starts at ``t_s``; draws d once."""
        p = self.params
        d = self._rng.normal(0.0, p.noise_std_n) if p.noise_std_n > 0.0 else 0.0
        wt = p.frequency_radps * t_s
        return p.bias_n + p.sin_amplitude_n * math.sin(wt) + p.cos_amplitude_n * math.cos(wt) + d
