"""A control law plus what a real controller adds: torque limits and fault handling."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rehab_config.schema import StackConfig
from rehab_controller.laws import LawOutput, make_law
from rehab_controller.reference import ReferenceSample
from rehab_controller.safety import SafetyMonitor
from rehab_plant.dynamics import FLOATS, Ops

__all__ = ['ControlResult', 'Controller', 'build_controller', 'control', 'limit_torque',
           'inputs_finite', 'limited_torque']


def limit_torque(ops: Ops, raw, limit):
    """The torque clipped to +-limit [N m], elementwise (floats or arrays)."""
    return ops.minimum(ops.maximum(raw, -limit), limit)


def inputs_finite(ops: Ops, q, v, force):
    """Whether the law may run on this tick's inputs: q, v (pairs) and ``force`` (a pair,
    or None when the law does not read it) all finite; a bool, or (B,) bools."""
    (q1, q2), (v1, v2) = q, v
    ok = ops.isfinite(q1) & ops.isfinite(q2) & ops.isfinite(v1) & ops.isfinite(v2)
    if force is not None:
        ok = ok & ops.isfinite(force[0]) & ops.isfinite(force[1])
    return ok


def limited_torque(ops: Ops, raw1, raw2, limit1, limit2):
    """The law's torque [N m] clipped to +-limit_i: (tau_1, tau_2, finite, saturated),
    ``saturated`` where a finite torque was clipped.  Floats, or (B,) arrays."""
    finite = ops.isfinite(raw1) & ops.isfinite(raw2)
    low, high = ops.maximum, ops.minimum          # limit_torque of each joint, inline
    torque1, torque2 = high(low(raw1, -limit1), limit1), high(low(raw2, -limit2), limit2)
    return torque1, torque2, finite, finite & ((torque1 != raw1) | (torque2 != raw2))


class ControlResult(NamedTuple):
    torque_nm: tuple[float, float]   # what is sent to the motors, within the limit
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

    def step(self, t_s: float, position_rad, velocity_radps, ref: ReferenceSample,
             force_n, dt_s: float) -> ControlResult:
        """One law step, limited: the arguments of the law's ``update`` (pairs or (2,)
        arrays; ``force_n`` None unless the law uses the handle force)."""
        if not inputs_finite(FLOATS, position_rad, velocity_radps, force_n):
            return self._fault('non-finite input')
        out = self.law.update(t_s, position_rad, velocity_radps, ref, force_n, dt_s)
        torque1, torque2, finite, saturated = limited_torque(FLOATS, *out.torque_nm,
                                                             self._limit1, self._limit2)
        if not finite:
            return self._fault('non-finite torque')   # the law skipped its adaptation
        self.saturated_ticks += saturated
        return ControlResult((torque1, torque2), saturated, out, None)

    def _fault(self, reason: str) -> ControlResult:
        self.faulted_ticks += 1
        return ControlResult((0.0, 0.0), False, None, reason)


def build_controller(cfg: StackConfig) -> Controller:
    """The configured law (``run.mode``) inside a Controller with the torque limit."""
    return Controller(make_law(cfg), cfg.safety.torque_limit_nm)


def control(controller: Controller, safety: SafetyMonitor, t_s: float, ref: ReferenceSample,
            position_rad, velocity_radps, force_n, dt_s: float) -> ControlResult:
    """Step 3 of a tick: joint limits and e-stop first, then the law.

    While a stop is active (e-stop, limit, or a non-finite law output, which latches
    one) the law is frozen and the configured stop's torque is sent instead.  After a
    watchdog stop the law takes the arm back through ``safety.reentry`` (a re-aligned
    reference, a torque ramp from G(q)); a late step holds (rehab_controller.reentry).
    """
    stop = safety.check_state(position_rad, velocity_radps, t_s)
    if stop is None:
        reentry = safety.reentry      # after a watchdog stop: blended back (its module)
        if reentry.holding:           # a late step: a hold, whoever applies it
            return ControlResult(reentry.hold_torque(t_s, position_rad, velocity_radps),
                                 False, None, 'late step: holding')
        ref = reentry.reference(t_s, position_rad, ref)
        result = controller.step(t_s, position_rad, velocity_radps, ref, force_n, dt_s)
        if result.fault is None:
            torque = reentry.torque(t_s, position_rad, velocity_radps, result.torque_nm)
            return result if torque is result.torque_nm else result._replace(torque_nm=torque)
        if result.fault != 'non-finite torque':
            return result
        stop = safety.latch_safe_stop('non-finite law output', t_s)
    torque = safety.stop_torque(t_s, np.asarray(position_rad, dtype=float),
                                np.asarray(velocity_radps, dtype=float))
    return ControlResult(tuple(torque.tolist()), False, None, stop)
