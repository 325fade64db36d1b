"""The stop of a rehabilitation arm: category 0 (power cut) or category 1 (controlled).

IEC 60204-1 names an uncontrolled stop *category 0* (torque removed at once) and a
controlled stop *category 1* (brake to standstill with power, then remove it) or
*category 2* (brake, then hold with power).  A patient is strapped to this arm, and
at 0 N m a vertical arm falls under gravity, so the default is controlled:

    decelerate:  tau = -D q' + G_hat(q)       (|D q'| clipped to max_brake_torque_nm)
                 once every |q'_i| <= capture_velocity, the position is captured as
                 q_c and a spring joins:  tau = -D q' - K_hold (q - q_c) + G_hat(q)
                 (damping alone cannot stop an arm a patient keeps pushing: the
                 drift would be J^T f / D)
    at rest      (every |q'_i| <= rest_velocity with q_c captured, or stop_time_s
                 passed, counted as an overrun):
                 after_stop = hold:  the same law keeps holding q_c   (category 2 hold)
                 after_stop = zero:  tau = 0                     (category 1 proper)

G_hat is the nominal gravity model (Table 1).  With the exact model, and |G| below the
torque limit, the kinetic energy K = 1/2 q'^T M q' obeys dK/dt = -q'^T D q' - q'^T J^T f
(Property 2, skew-symmetric M' - 2C): with no user force it decreases monotonically,
clipped or not (clipping keeps tau_i - G_i on the side of -D_i q'_i); the spring adds
its potential 1/2 (q - q_c)^T K (q - q_c), so K + spring energy decreases.

Pure logic on floats and (2,) arrays; the callers pass time, state and gravity.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rehab_config.schema import StopParams

__all__ = ['ControlledStop', 'GravityModel']

GravityModel = Callable[[np.ndarray], np.ndarray]   # q (2,) [rad] -> G(q) (2,) [N m]


class ControlledStop:
    """Torque of an engaged stop, tick by tick.

    :meth:`engage` starts a stop (idempotent while one is running); :meth:`torque`
    gives the torque to apply at ``t_s`` for the measured state; :meth:`release`
    ends it.  ``phase`` is ``None`` (not stopping), ``'decelerate'``, ``'hold'``
    or ``'zero'``.
    """

    def __init__(self, params: StopParams, torque_limit_nm: np.ndarray,
                 gravity: GravityModel):
        self.params = params
        self._limit = np.asarray(torque_limit_nm, dtype=float)
        self._damping = np.asarray(params.damping_nms_per_rad, dtype=float)
        self._max_brake = np.asarray(params.max_brake_torque_nm, dtype=float)
        self._stiffness = np.asarray(params.hold_stiffness_nm_per_rad, dtype=float)
        self._gravity = gravity
        self.phase: str | None = None
        self.started_s = float('nan')
        self.rest_reached_s = float('nan')   # when the arm came to rest (nan: not yet)
        self.overruns = 0                     # stops that did not reach rest in time
        self._capture_position: np.ndarray | None = None
        self.captured_s = float('nan')        # when the hold spring joined

    @property
    def capture_position_rad(self) -> np.ndarray | None:
        """q_c (2,) [rad], where the hold spring is anchored (None before capture)."""
        return self._capture_position

    @property
    def engaged(self) -> bool:
        return self.phase is not None

    def engage(self, t_s: float) -> bool:
        """Start a stop at ``t_s``; True if none was running."""
        if self.phase is not None:
            return False
        self.started_s = float(t_s)
        self.rest_reached_s = float('nan')
        self.phase = 'zero' if self.params.category == 0 else 'decelerate'
        self._capture_position = None
        return True

    def report(self) -> dict:
        """JSON-ready state of the newest stop (None for times not reached)."""
        def t(value: float) -> float | None:
            return None if math.isnan(value) else value
        return {'phase': self.phase, 'started_s': t(self.started_s),
                'captured_s': t(self.captured_s), 'rest_reached_s': t(self.rest_reached_s),
                'overruns': self.overruns}

    def release(self) -> None:
        self.phase = None

    def torque(self, t_s: float, position_rad: np.ndarray,
               velocity_radps: np.ndarray) -> np.ndarray:
        """Torque (2,) [N m] of the engaged stop, within the torque limit.

        A non-finite state (a lost sensor) can only be answered without power.
        """
        if self.phase is None:
            raise RuntimeError('ControlledStop.torque() called while no stop is engaged')
        q = np.asarray(position_rad, dtype=float)
        v = np.asarray(velocity_radps, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return np.zeros(2)
        if self.phase == 'decelerate':
            speed = float(np.max(np.abs(v)))
            if self._capture_position is None and speed <= self.params.capture_velocity_radps:
                self._capture_position = q.copy()
                self.captured_s = float(t_s)
            at_rest = (self._capture_position is not None
                       and speed <= self.params.rest_velocity_radps)
            if at_rest or t_s - self.started_s >= self.params.stop_time_s:
                self.overruns += not at_rest
                self.rest_reached_s = float(t_s) if at_rest else float('nan')
                if self._capture_position is None:
                    self._capture_position = q.copy()
                    self.captured_s = float(t_s)
                self.phase = 'hold' if self.params.after_stop == 'hold' else 'zero'
        if self.phase == 'zero':
            return np.zeros(2)
        brake = np.clip(-self._damping * v, -self._max_brake, self._max_brake)
        tau = self._gravity(q) + brake
        if self._capture_position is not None:
            tau = tau - self._stiffness * (q - self._capture_position)
        return np.clip(tau, -self._limit, self._limit)
