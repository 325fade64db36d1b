"""A control law plus what a real controller adds: torque limits and fault handling."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rehab_config.schema import StackConfig
from rehab_controller.laws import LawOutput, make_law
from rehab_controller.reference import ReferenceSample
from rehab_controller.safety import SafetyMonitor

__all__ = ['ControlResult', 'Controller', 'build_controller', 'control', 'control_values']


def _finite(values: np.ndarray) -> bool:
    # Cheaper than np.all(np.isfinite()) for the (2,) vectors of every tick.
    return math.isfinite(values[0]) and math.isfinite(values[1])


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
        self._limit1, self._limit2 = (float(v) for v in self.torque_limit_nm)
        self.saturated_ticks = 0
        self.faulted_ticks = 0

    def step(self, t_s: float, position_rad: np.ndarray, velocity_radps: np.ndarray,
             ref: ReferenceSample, force_n: np.ndarray | None, dt_s: float) -> ControlResult:
        if not (_finite(position_rad) and _finite(velocity_radps)
                and (force_n is None or _finite(force_n))):
            return self._fault('non-finite input')
        out = self.law.update(t_s, position_rad, velocity_radps, ref, force_n, dt_s)
        if not _finite(out.torque_nm):
            return self._fault('non-finite torque')   # the law skipped its adaptation
        torque1, torque2, saturated = self._limit(float(out.torque_nm[0]),
                                                  float(out.torque_nm[1]))
        return ControlResult(np.array((torque1, torque2)), saturated, out, None)

    def step_values(self, position_rad, velocity_radps, ref_values, dt_s: float):
        """:meth:`step` on plain floats, for a law with ``update_values`` (the NN laws).

        Parameters
        ----------
        position_rad, velocity_radps : (float, float)
            q [rad] and q' [rad/s].
        ref_values : ((float, float), (float, float), (float, float))
            q_d, q_d', q_d'' as Reference.sample_values.
        dt_s : float
            Loop period [s].

        Returns
        -------
        ((float, float), bool, tuple or None, str or None)
            The fields of ControlResult: torque [N m], saturated, the law's
            ``update_values`` (None when faulted) and the fault.
        """
        (q1, q2), (v1, v2) = position_rad, velocity_radps
        if not (_finite((q1, q2)) and _finite((v1, v2))):
            self.faulted_ticks += 1
            return (0.0, 0.0), False, None, 'non-finite input'
        out = self.law.update_values(position_rad, velocity_radps, ref_values, dt_s)
        raw1, raw2 = out[0]
        if not _finite((raw1, raw2)):
            self.faulted_ticks += 1                   # the law skipped its adaptation
            return (0.0, 0.0), False, None, 'non-finite torque'
        torque1, torque2, saturated = self._limit(raw1, raw2)
        return (torque1, torque2), saturated, out, None

    def _limit(self, raw1: float, raw2: float) -> tuple[float, float, bool]:
        """The law's torque clipped to the limit, and whether it was; counted."""
        torque1 = min(max(raw1, -self._limit1), self._limit1)
        torque2 = min(max(raw2, -self._limit2), self._limit2)
        saturated = torque1 != raw1 or torque2 != raw2
        self.saturated_ticks += saturated
        return torque1, torque2, saturated

    def _fault(self, reason: str) -> ControlResult:
        self.faulted_ticks += 1
        return ControlResult(np.zeros(2), False, None, reason)


def build_controller(cfg: StackConfig) -> Controller:
    """The configured law (``run.mode``) inside a Controller with the torque limit."""
    law = make_law(cfg.run.mode, cfg.gain_set, cfg.controller, cfg.robot, cfg.scenario)
    return Controller(law, cfg.safety.torque_limit_nm)


def control(controller: Controller, safety: SafetyMonitor, t_s: float, ref: ReferenceSample,
            position_rad: np.ndarray, velocity_radps: np.ndarray, force_n: np.ndarray | None,
            dt_s: float) -> ControlResult:
    """Step 3 of a tick: joint limits and e-stop first, then the law.

    While a stop is active (e-stop, limit, or a non-finite law output, which latches
    one) the law is frozen and the configured stop's torque is sent instead.
    """
    stop = safety.check_state(position_rad, velocity_radps, t_s)
    if stop is None:
        result = controller.step(t_s, position_rad, velocity_radps, ref, force_n, dt_s)
        if result.fault != 'non-finite torque':
            return result
        stop = safety.latch_safe_stop('non-finite law output', t_s)
    return ControlResult(safety.stop_torque(t_s, position_rad, velocity_radps), False, None,
                         stop)


def control_values(controller: Controller, safety: SafetyMonitor, t_s: float, ref_values,
                   position_rad, velocity_radps, dt_s: float):
    """:func:`control` on plain floats, for a law with ``update_values`` (the NN laws):
    the same decisions in the same order, returned as Controller.step_values returns
    them.  Used by the offline loop, where building the arrays cost more than the law."""
    stop = safety.check_state(position_rad, velocity_radps, t_s)
    if stop is None:
        result = controller.step_values(position_rad, velocity_radps, ref_values, dt_s)
        if result[3] != 'non-finite torque':
            return result
        stop = safety.latch_safe_stop('non-finite law output', t_s)
    torque = safety.stop_torque(t_s, np.array(position_rad), np.array(velocity_radps))
    return tuple(torque.tolist()), False, None, stop
