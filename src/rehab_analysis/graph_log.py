"""Turn the per-node logs of a graph run into the same Trajectory and summary as offline.

The plant logs what only the simulator knows (true state, user force); the
controller logs what it computed.  Rows are joined on the tick index.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rehab_analysis.summary import Trajectory
from rehab_analysis.tick_chunks import read_chunks

__all__ = ['load_node_log', 'load_tick_log', 'forward_fill', 'assemble_trajectory',
           'trajectory_from_controller']


def load_node_log(run_dir: Path, node: str) -> tuple[dict[str, np.ndarray], dict] | None:
    """(arrays, stats) of a node: its per-tick log from the chunks it wrote as the run
    went (``<node>.chunks/``, rehab_node_base.tick_log) and its end-of-run arrays
    (``<node>.npz``, if any), with the statistics it wrote at shutdown; None if it
    wrote no statistics (killed before the end)."""
    meta = Path(run_dir) / f'{node}.json'
    if not meta.exists():
        return None
    return load_tick_log(run_dir, node), json.loads(meta.read_text())


def load_tick_log(run_dir: Path, node: str) -> dict[str, np.ndarray]:
    """A node's arrays: the chunks of its per-tick log and its end-of-run ``<node>.npz``
    (also of a node killed before it wrote its statistics: the chunks it handed over)."""
    run_dir = Path(run_dir)
    arrays = read_chunks(run_dir / f'{node}.chunks') or {}
    npz = run_dir / f'{node}.npz'
    if npz.exists():
        with np.load(npz) as data:
            arrays.update({k: data[k] for k in data.files})
    return arrays


def forward_fill(rows: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Hold the last valid row over invalid ones (zero-order hold of a missed tick)."""
    out = rows.copy()
    last = None
    for k in range(len(out)):
        if valid[k]:
            last = out[k]
        elif last is not None:
            out[k] = last
    return out


def assemble_trajectory(plant: dict[str, np.ndarray], controller: dict[str, np.ndarray],
                        ticks: int, uses_observer: bool, hold_missing: bool
                        ) -> tuple[Trajectory, int]:
    """Join both logs over the first ``ticks`` ticks.

    Returns the trajectory and the number of ticks for which the controller logged
    no command.  With ``hold_missing`` (wall clock) such ticks repeat the previous
    row, which is what the plant's zero-order hold actually applied.
    """
    n = ticks
    computed = controller['computed'][:n]
    missing = int(n - np.count_nonzero(computed))

    def c(name: str) -> np.ndarray:
        rows = controller[name][:n]
        return forward_fill(rows, computed) if hold_missing else rows

    estimate = c('velocity_used_radps') if uses_observer else np.full((n, 2), np.nan)
    # Wall clock: the torque that acted is what the plant applied (held commands,
    # zeros from its watchdog or e-stop); in lockstep both logs hold the same values.
    torque = plant['applied_torque_nm'][:n] if hold_missing else c('torque_nm')
    traj = Trajectory(
        t_s=plant['t_s'][:n], position_rad=plant['position_rad'][:n],
        velocity_radps=plant['velocity_radps'][:n], reference_rad=c('reference_rad'),
        reference_velocity_radps=c('reference_velocity_radps'),
        velocity_estimate_radps=estimate, torque_nm=torque,
        saturated=c('saturated').astype(bool), weight_norm=c('weight_norm'),
        nn_torque_nm=c('nn_torque_nm'), z2_radps=c('z2_radps'),
        force_n=plant['force_n'][:n])
    return traj, missing


def trajectory_from_controller(controller: dict[str, np.ndarray], dt_s: float) -> Trajectory:
    """With an external driver only the controller's view exists: the measured
    position stands in for the true one, and the true velocity is unknown (NaN)."""
    rows = np.flatnonzero(controller['computed'])
    nan2 = np.full((len(rows), 2), np.nan)
    return Trajectory(
        t_s=rows * dt_s, position_rad=controller['position_used_rad'][rows],
        velocity_radps=controller['velocity_used_radps'][rows],
        reference_rad=controller['reference_rad'][rows],
        reference_velocity_radps=controller['reference_velocity_radps'][rows],
        velocity_estimate_radps=nan2, torque_nm=controller['torque_nm'][rows],
        saturated=controller['saturated'][rows].astype(bool),
        weight_norm=controller['weight_norm'][rows], nn_torque_nm=controller['nn_torque_nm'][rows],
        z2_radps=controller['z2_radps'][rows], force_n=nan2.copy())
