"""What the controller node writes per step: its tick log and /controller/status (no rclpy)."""
from __future__ import annotations

import numpy as np

from rehab_controller.controller import ControlResult
from rehab_controller.reference import ReferenceSample

__all__ = ['ControllerLog', 'diagnostic_values', 'status_values']

_NAN2 = (np.nan, np.nan)


class ControllerLog:
    """Per-tick arrays (``n`` ticks; rows of ticks never computed stay NaN/False),
    the step count, the newest tick and the newest |z1| [rad] (for /diagnostics)."""

    def __init__(self, n: int):
        self.arrays = {
            'reference_rad': np.full((n, 2), np.nan),
            'reference_velocity_radps': np.full((n, 2), np.nan),
            'velocity_used_radps': np.full((n, 2), np.nan),
            'position_used_rad': np.full((n, 2), np.nan),
            'torque_nm': np.full((n, 2), np.nan), 'saturated': np.zeros(n, dtype=bool),
            'weight_norm': np.full((n, 2), np.nan), 'nn_torque_nm': np.full((n, 2), np.nan),
            'z2_radps': np.full((n, 2), np.nan), 'computed': np.zeros(n, dtype=bool),
        }
        self.n = n
        self.steps = 0
        self.last_z1_norm = float('nan')
        self.last_tick = -1          # the newest tick computed

    def record(self, k: int, ref: ReferenceSample, position_rad, velocity_radps,
               result: ControlResult) -> None:
        self.steps += 1
        self.last_tick = max(self.last_tick, k)
        if result.law is not None:
            self.last_z1_norm = float(np.hypot(*result.law.errors.z1))
        if not 0 <= k < self.n:
            return
        law, a = result.law, self.arrays
        a['reference_rad'][k] = ref.position_rad
        a['reference_velocity_radps'][k] = ref.velocity_radps
        a['velocity_used_radps'][k] = velocity_radps
        a['position_used_rad'][k] = position_rad
        a['torque_nm'][k] = result.torque_nm
        a['saturated'][k] = result.saturated
        a['weight_norm'][k] = law.weight_norm if law else _NAN2
        a['nn_torque_nm'][k] = law.nn_torque_nm if law else _NAN2
        a['z2_radps'][k] = law.errors.z2 if law else _NAN2
        a['computed'][k] = True


def status_values(t_s: float, velocity_radps, result: ControlResult) -> dict:
    """The STATUS_FIELDS of one step (NaN where the tick was faulted)."""
    law = result.law
    z1 = law.errors.z1 if law else _NAN2
    z2 = law.errors.z2 if law else _NAN2
    wn = law.weight_norm if law else _NAN2
    nn = law.nn_torque_nm if law else _NAN2
    raw = law.torque_nm if law else _NAN2
    return {
        't_s': t_s, 'z1_1': z1[0], 'z1_2': z1[1], 'z2_1': z2[0], 'z2_2': z2[1],
        'weight_norm_1': wn[0], 'weight_norm_2': wn[1], 'nn_torque_1': nn[0],
        'nn_torque_2': nn[1], 'torque_raw_1': raw[0], 'torque_raw_2': raw[1],
        'saturated': float(result.saturated), 'faulted': float(result.fault is not None),
        'velocity_used_1': velocity_radps[0], 'velocity_used_2': velocity_radps[1]}


def diagnostic_values(stats: dict, log: ControllerLog, safety, latency_ms) -> dict:
    """The controller's /diagnostics key/values: its statistics (without the events),
    |z1|, the e-stop and safe stop, and the p99 latency once there is one."""
    values = {k: v for k, v in stats.items() if k != 'safety_events'}
    values.update(z1_norm=f'{log.last_z1_norm:.3e}', estop=safety.estop,
                  safe_stop=safety.safe_stop_reason or '')
    s = latency_ms.summary()
    if s['count']:
        values['latency_ms.p99'] = f"{s['p99']:.3f}"
    return values
