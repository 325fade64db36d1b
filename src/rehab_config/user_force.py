"""The user's force on the handle, f(t) of Section 4, with seeded Gaussian noise.

The simulated patient of ``plant.user_force``: here, beside its parameters, because
every simulated plant feels it (rehab_plant and the MuJoCo driver, which must not
import rehab_plant), not only the closed-form one."""
from __future__ import annotations

import math

import numpy as np

from rehab_config.schema import UserForceParams

__all__ = ['UserForce', 'force_component']

NOISE_BLOCK = 1024        # draws of d_k per call of the generator


def force_component(bias, sin_amplitude, cos_amplitude, sin_wt, cos_wt, noise):
    """One component of f(t_k) = bias + a_s sin(w t_k) + a_c cos(w t_k) + d_k [N],
    elementwise."""
    return bias + sin_amplitude * sin_wt + cos_amplitude * cos_wt + noise


class UserForce:
    """f(t_k) = bias + a_s sin(w t_k) + a_c cos(w t_k) + d_k, one d_k per tick [N].

    The same draw d_k enters both components, as the paper writes ``d(t)`` in both.
    The force is held over the tick [t_k, t_k+1) like the torque, so the force a
    force sensor reports at t_k is exactly the force that acts until t_k+1.
    """

    def __init__(self, params: UserForceParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng
        # Plain floats: evaluated every tick, where numpy's per-call cost dominates.
        self._bias = tuple(float(v) for v in params.bias_n)
        self._sin = tuple(float(v) for v in params.sin_amplitude_n)
        self._cos = tuple(float(v) for v in params.cos_amplitude_n)
        # d_k drawn NOISE_BLOCK at a time: one normal(size=N) call gives the same numbers
        # as N scalar draws (numpy draws them in order), at a fraction of the per-call cost
        self._noise: list[float] = []
        self._next = 0

    def sample(self, t_s: float) -> np.ndarray:
        """The force over the tick that starts at ``t_s``; draws d_k once.

        Parameters
        ----------
        t_s : float
            Start of the tick, t_k [s].

        Returns
        -------
        (2,) ndarray
            End-point force f(t_k) [N], held until t_k+1.
        """
        return np.array(self.sample_values(t_s))

    def sample_values(self, t_s: float) -> tuple[float, float]:
        """:meth:`sample` as plain floats (f_x, f_y) [N]; draws d_k once."""
        p = self.params
        d = self._draw() if p.noise_std_n > 0.0 else 0.0
        wt = p.frequency_radps * t_s
        s, c = math.sin(wt), math.cos(wt)
        (b1, b2), (s1, s2), (c1, c2) = self._bias, self._sin, self._cos
        return force_component(b1, s1, c1, s, c, d), force_component(b2, s2, c2, s, c, d)

    def _draw(self) -> float:
        """The next d_k ~ N(0, noise_std_n^2) of the seeded stream."""
        if self._next == len(self._noise):
            self._noise = self._rng.normal(0.0, self.params.noise_std_n,
                                           size=NOISE_BLOCK).tolist()
            self._next = 0
        d = self._noise[self._next]
        self._next += 1
        return d
