"""A control law plus what a real controller adds: torque limits and fault handling."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rehab_controller.laws import LawOutput
from rehab_controller.reference import ReferenceSample

__all__ = ['ControlResult', 'Controller']


class ControlResult(NamedTuple):
    torque_nm: np.ndarray      # (2,) what is sent to the motors, within the limit
    saturated: bool            # the law asked for more than the limit on some joint
    law: LawOutput | None      # None when the tick was faulted (zero torque sent)
    fault: str | None          # why zero torque was sent, else None


class Controller:
    """Wraps a law: clips to ``torque_limit_nm`` and never emits a non-finite torque.

    Saturation is never silent: every clipped tick is counted in ``saturated_ticks``.
    If the inputs or the law's output are not finite, the command is zero torque
    and ``faulted_ticks`` counts it (the law's state is left as it was).
    """

    def __init__(self, law, torque_limit_nm: np.ndarray):
        self.law = law
        self.torque_limit_nm = np.asarray(torque_limit_nm, dtype=float)
        self.saturated_ticks = 0
        self.faulted_ticks = 0

    def step(self, t_s: float, position_rad: np.ndarray, velocity_radps: np.ndarray,
             ref: ReferenceSample, force_n: np.ndarray | None, dt_s: float) -> ControlResult:
        inputs_finite = (np.all(np.isfinite(position_rad)) and np.all(np.isfinite(velocity_radps))
                         and (force_n is None or np.all(np.isfinite(force_n))))
        if not inputs_finite:
            return self._fault('non-finite input')
        weights = getattr(self.law, 'weights', None)
        saved = None if weights is None else weights.copy()
        out = self.law.update(t_s, position_rad, velocity_radps, ref, force_n, dt_s)
        if not np.all(np.isfinite(out.torque_nm)):
            if saved is not None:
                self.law.weights[...] = saved
            return self._fault('non-finite torque')
        torque = np.clip(out.torque_nm, -self.torque_limit_nm, self.torque_limit_nm)
        saturated = bool(np.any(torque != out.torque_nm))
        self.saturated_ticks += saturated
        return ControlResult(torque, saturated, out, None)

    def _fault(self, reason: str) -> ControlResult:
        self.faulted_ticks += 1
        return ControlResult(np.zeros(2), False, None, reason)
