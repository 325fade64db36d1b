"""The run summary: one definition shared by simulate.py, bringup.py and analyze.py.

Keys (kept stable on purpose; the graph and the bag analysis emit the same ones):
mode, scenario, clock, gains, network, duration_s, ticks, settle_s, rms_error_rad[2],
max_abs_error_rad[2] (t >= settle_s), torque_min_nm[2], torque_max_nm[2] (t >= 1 s),
saturated_ticks, weight_norm_final[2], velocity_estimate_rms_error[2] (t >= 1 s, None
without the observer), stable, wall_time_s, real_time_factor.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from rehab_config.schema import RunParams

__all__ = ['Trajectory', 'compute_summary', 'timing_summary', 'TORQUE_WINDOW_START_S',
           'format_summary_table', 'summary_differences', 'SUMMARY_REL']


TORQUE_WINDOW_START_S = 1.0   # torque range and estimate error skip the first transient
# Two summaries of the same run (offline, graph, bag) agree to this relative tolerance;
# they are computed from the same float64 data, so only summation order can differ.
SUMMARY_REL = 1e-9


@dataclass
class Trajectory:
    """Per-tick log of a run; row k belongs to t_k = k dt.  Shapes (N,) or (N, 2)."""

    t_s: np.ndarray
    position_rad: np.ndarray           # true joint position
    velocity_radps: np.ndarray         # true joint velocity
    reference_rad: np.ndarray
    reference_velocity_radps: np.ndarray
    velocity_estimate_radps: np.ndarray  # observer output; NaN rows without observer
    torque_nm: np.ndarray              # command computed at t_k (after the limit)
    saturated: np.ndarray              # (N,) bool
    weight_norm: np.ndarray            # ||W_i|| after tick k; zeros for model-based
    nn_torque_nm: np.ndarray           # W^T S(Z) at t_k; zeros for model-based
    z2_radps: np.ndarray               # z2 as the controller saw it (z2_hat in OF)
    force_n: np.ndarray                # user force acting over [t_k, t_k+1)

    @classmethod
    def empty(cls, ticks: int) -> Trajectory:
        values = {}
        for f in fields(cls):
            if f.name == 't_s':
                values[f.name] = np.full(ticks, np.nan)
            elif f.name == 'saturated':
                values[f.name] = np.zeros(ticks, dtype=bool)
            else:
                values[f.name] = np.full((ticks, 2), np.nan)
        return cls(**values)

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data) -> Trajectory:
        return cls(**{f.name: np.asarray(data[f.name]) for f in fields(cls)})

    def save(self, path) -> None:
        np.savez_compressed(path, **self.as_dict())

    @classmethod
    def load(cls, path) -> Trajectory:
        with np.load(path) as data:
            return cls.from_dict(data)


def _list(values: np.ndarray) -> list[float]:
    return [float(v) for v in values]


def _from(t: np.ndarray, start_s: float, ascending: bool):
    """The rows with t >= start_s: a slice when t is ascending (no copy; the same rows),
    else a boolean mask."""
    if ascending:
        return slice(int(np.searchsorted(t, start_s, side='left')), None)
    return t >= start_s


def _column_max(values: np.ndarray) -> np.ndarray:
    """np.max(values, axis=0) of an (N, 2) array, one column at a time: the same values
    (a maximum does not depend on the order; NaN propagates alike), without the
    strided axis-0 reduction numpy runs over a two-column array."""
    return np.array([values[:, j].max() for j in range(values.shape[1])])


def _column_min(values: np.ndarray) -> np.ndarray:
    """np.min(values, axis=0), one column at a time (as _column_max)."""
    return np.array([values[:, j].min() for j in range(values.shape[1])])


def compute_summary(traj: Trajectory, run: RunParams, *, clock: str, wall_time_s: float,
                    uses_observer: bool) -> dict[str, Any]:
    """Metrics of one run, as plain JSON-ready values.

    ``run`` names the run (mode, scenario, gains, duration) and sets the error window
    (``settle_s``) and the stability bound; ``clock`` is offline, sim or wall.
    """
    settle_s, stability_error_bound_rad = run.settle_s, run.stability_error_bound_rad
    t = traj.t_s
    error = traj.position_rad - traj.reference_rad
    ascending = bool(len(t) < 2 or np.all(t[1:] >= t[:-1]))   # False with a NaN time
    settled = _from(t, settle_s - 1e-9, ascending)
    after_transient = _from(t, TORQUE_WINDOW_START_S - 1e-9, ascending)
    all_finite = bool(np.all(np.isfinite(traj.position_rad))
                      and np.all(np.isfinite(traj.torque_nm)))
    e = error[settled]
    rms = np.sqrt(np.mean(e ** 2, axis=0)) if len(e) else np.full(2, np.nan)
    max_abs = _column_max(np.abs(e)) if len(e) else np.full(2, np.nan)
    tau = traj.torque_nm[after_transient]
    if uses_observer and len(t[after_transient]):
        est = traj.velocity_estimate_radps[after_transient] - traj.velocity_radps[after_transient]
        vel_rms: list[float] | None = _list(np.sqrt(np.mean(est ** 2, axis=0)))
    elif uses_observer:
        vel_rms = [math.nan, math.nan]
    else:
        vel_rms = None
    # Stable: finite, error within the bound after settling, and the torque limit not
    # hit after the initial transient (a loop that only stays small because the motor
    # saturates, bang-bang, is an unstable loop held by the limit).
    saturated_late = int(np.sum(traj.saturated[after_transient]))
    stable = bool(all_finite and np.all(np.isfinite(max_abs))
                  and np.all(max_abs < stability_error_bound_rad) and saturated_late == 0)
    simulated_s = len(t) * (t[1] - t[0]) if len(t) > 1 else 0.0
    return {
        'mode': run.mode, 'scenario': run.scenario, 'clock': clock, 'gains': run.gains,
        'network': run.network,
        'duration_s': float(run.duration_s), 'ticks': int(len(t)), 'settle_s': float(settle_s),
        'rms_error_rad': _list(rms), 'max_abs_error_rad': _list(max_abs),
        'torque_min_nm': _list(_column_min(tau)) if len(tau) else [math.nan, math.nan],
        'torque_max_nm': _list(_column_max(tau)) if len(tau) else [math.nan, math.nan],
        'saturated_ticks': int(np.sum(traj.saturated)),
        'weight_norm_final': _list(traj.weight_norm[-1]),
        'velocity_estimate_rms_error': vel_rms,
        'stable': stable,
        'wall_time_s': float(wall_time_s),
        'real_time_factor': float(simulated_s / wall_time_s) if wall_time_s > 0 else math.inf,
    }


def summary_differences(expected: dict, actual: dict, *, skip: Iterable[str] = (),
                        rel: float = SUMMARY_REL) -> list[str]:
    """Keys of ``expected`` (but ``skip``) whose value differs in ``actual``, nested keys
    dotted; floats equal within ``rel`` relative, NaN equal to NaN.  Empty: the same."""
    def same(a: Any, b: Any) -> bool:
        if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
            return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= rel * max(
                abs(a), abs(b), 1e-300)
        if isinstance(a, list) and isinstance(b, list):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
        return a == b
    differences = []
    for key, value in expected.items():
        if key in skip:
            continue
        if key not in actual:
            differences.append(f'{key}: missing')
        elif isinstance(value, dict) and isinstance(actual[key], dict):
            differences += [f'{key}.{d}' for d in summary_differences(value, actual[key],
                                                                      rel=rel)]
            differences += [f'{key}.{k}: extra' for k in actual[key].keys() - value.keys()]
        elif not same(value, actual[key]):
            differences.append(f'{key}: {value!r} != {actual[key]!r}')
    return differences


def _fmt(value: Any) -> str:
    """A value as the table shows it: floats to 4 significant digits, at any depth."""
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if isinstance(value, dict):
        shown = {k: v for k, v in value.items() if v is not None}
        return ', '.join(f'{k} {_fmt(v)}' for k, v in shown.items()) if shown else 'none'
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


def _percentiles(stats: Mapping[str, Any] | None) -> dict[str, Any]:
    stats = stats or {}
    return {k: stats.get(k) for k in ('p50', 'p99', 'max')}


def timing_summary(plant_stats: Mapping[str, Any] | None, *, messages_rejected: int,
                   ticks_without_command: int,
                   latency_ms: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The summary's ``timing`` object, for a graph run and for its bag alike.

    ``plant_stats`` are the plant's end-of-run statistics (its node log, or the
    ``/rehab/run_info`` it latched): period and sample-to-command latency percentiles
    [ms], deadline misses, stale commands.  None against an external driver, whose
    timing is its own to measure; then ``latency_ms`` is the controller's (sample stamp
    to command sent) and the plant's counts are None.
    """
    plant = plant_stats or {}
    return {
        'period_ms': _percentiles(plant.get('period_ms')),
        'latency_ms': _percentiles(latency_ms if latency_ms is not None
                                   else plant.get('latency_ms')),
        'deadline_misses': None if plant_stats is None
        else int(plant.get('deadline_misses', 0)),
        'messages_rejected': int(messages_rejected),
        'ticks_without_command': int(ticks_without_command),
        'stale_commands': None if plant_stats is None else int(plant.get('stale_commands', 0)),
    }


def _empty(value: Any) -> bool:
    """None, or a mapping of nothing but None (sim-clock runs have no period timing)."""
    return value is None or (isinstance(value, dict) and bool(value)
                             and all(_empty(v) for v in value.values()))


def format_summary_table(summary: dict[str, Any]) -> str:
    """A readable two-column table of a summary.

    Nested dicts are flattened one level (``timing.latency_ms``), floats are rounded to
    4 significant digits, and fields without a value (None) are left out.
    """
    rows = []
    for key, value in summary.items():
        if _empty(value):
            continue
        if isinstance(value, dict) and value:
            rows += [(f'{key}.{sub}', _fmt(v)) for sub, v in value.items() if not _empty(v)]
        else:
            rows.append((key, _fmt(value)))
    width = max((len(k) for k, _ in rows), default=0)
    return '\n'.join(f'  {k:<{width}}  {v}' for k, v in rows)
