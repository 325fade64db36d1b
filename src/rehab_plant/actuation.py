"""Sensor-to-torque latency: which torque acts during which part of a tick."""
from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ['ActuationDelay']


class ActuationDelay:
    """Delays each commanded torque by ``latency_s`` (0 = applied at once).

    The torque computed from the sample at t_k takes effect at t_k + latency; the
    previous torque acts until then, and zero acts before the first command.  With
    latency = m dt + r (0 <= r < dt) the tick [t_k, t_k+1) therefore sees
    tau_{k-m-1} for r seconds and then tau_{k-m} for dt - r seconds.
    """

    @classmethod
    def from_config(cls, cfg) -> ActuationDelay:
        """The emulated latency ``run.latency_ms`` of a StackConfig."""
        return cls(cfg.run.latency_ms * 1e-3, cfg.dt_s)

    def __init__(self, latency_s: float, dt_s: float):
        """
        Parameters
        ----------
        latency_s : float
            Sensor-to-torque delay [s], finite and >= 0.
        dt_s : float
            Tick length [s].
        """
        if latency_s < 0.0 or not math.isfinite(latency_s):
            raise ValueError(f'latency_s: expected a finite number >= 0, got {latency_s}')
        self.dt_s = dt_s
        self.whole_ticks = int(math.floor(latency_s / dt_s + 1e-9))
        remainder = latency_s - self.whole_ticks * dt_s
        self.remainder_s = remainder if remainder > 1e-12 else 0.0
        # (tau_1, tau_2) tuples [N m]: plain floats are copies, so nothing aliases
        self._history: deque[tuple[float, float]] = deque(
            [(0.0, 0.0)] * (self.whole_ticks + 1), maxlen=self.whole_ticks + 2)

    def segments(self, torque_nm: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """Push tau_k and return the torque pieces of tick k.

        Parameters
        ----------
        torque_nm : (2,) array_like
            tau_k, computed from the sample at t_k [N m].

        Returns
        -------
        list of (float, (2,) ndarray)
            (duration [s], torque [N m]) in order; one piece, or two when the
            latency is not a whole number of ticks.  Durations sum to dt.
        """
        return [(duration, np.array(torque)) for duration, torque
                in self.segments_values(float(torque_nm[0]), float(torque_nm[1]))]

    def segments_values(self, tau1: float, tau2: float
                        ) -> list[tuple[float, tuple[float, float]]]:
        """:meth:`segments` on plain floats: tau_k = (tau1, tau2) [N m] in, the
        (duration [s], (tau_1, tau_2) [N m]) pieces of tick k out."""
        history = self._history
        history.append((tau1, tau2))
        newest_applied = history[-1 - self.whole_ticks]
        if self.remainder_s == 0.0:
            return [(self.dt_s, newest_applied)]
        previous = history[-2 - self.whole_ticks]
        return [(self.remainder_s, previous), (self.dt_s - self.remainder_s, newest_applied)]
