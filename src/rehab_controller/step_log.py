"""What the controller node writes per step: its tick log and /controller/status (no rclpy)."""
from __future__ import annotations

import numpy as np

from rehab_controller.controller import ControlResult
from rehab_controller.reference import ReferenceSample
from rehab_node_base.tick_log import TickLog

__all__ = ['LOG_COLUMNS', 'ControllerLog', 'diagnostic_values', 'status_values']

_NAN2 = (np.nan, np.nan)
_PAIR = ((2,), float)
# column -> (row shape, dtype); rows of ticks never computed stay NaN/False
LOG_COLUMNS = {
    'reference_rad': _PAIR, 'reference_velocity_radps': _PAIR, 'velocity_used_radps': _PAIR,
    'position_used_rad': _PAIR, 'torque_nm': _PAIR, 'saturated': ((), bool),
    'weight_norm': _PAIR, 'nn_torque_nm': _PAIR, 'z2_radps': _PAIR, 'computed': ((), bool),
}


class ControllerLog:
    """The per-tick log (``n`` ticks, into ``tick_log``: written in chunks as the run
    goes, rehab_node_base.tick_log; None: kept in memory), the step count, the newest
    tick and the newest |z1| [rad] (for /diagnostics)."""

    def __init__(self, n: int, tick_log: TickLog | None = None):
        self.tick_log = tick_log if tick_log is not None else TickLog(
            None, n, LOG_COLUMNS, keep=True)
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
        law = result.law
        a, i = self.tick_log.at(k)
        a['reference_rad'][i] = ref.position_rad
        a['reference_velocity_radps'][i] = ref.velocity_radps
        a['velocity_used_radps'][i] = velocity_radps
        a['position_used_rad'][i] = position_rad
        a['torque_nm'][i] = result.torque_nm
        a['saturated'][i] = result.saturated
        a['weight_norm'][i] = law.weight_norm if law else _NAN2
        a['nn_torque_nm'][i] = law.nn_torque_nm if law else _NAN2
        a['z2_radps'][i] = law.errors.z2 if law else _NAN2
        a['computed'][i] = True

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The whole log so far, assembled (tests and short runs)."""
        return self.tick_log.arrays()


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
