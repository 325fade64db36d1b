"""The summary of one graph run, from the logs its nodes wrote at shutdown.

Every run leaves a summary: when a node was killed before it wrote its log, the
summary is made from what the others wrote, marked incomplete, and names the node
whose log is missing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rehab_analysis.graph_log import assemble_trajectory, load_node_log, trajectory_from_controller
from rehab_analysis.summary import compute_summary, timing_summary
from rehab_bringup.nodes import GRAPH_NODES
from rehab_config.schema import NODE_NAMES
from rehab_safety.events import safety_report

__all__ = ['summarize', 'summarize_external', 'table_view']


def summarize(args, cfg, run_dir: Path, node_names: list[str],
              teardown_hangs: dict[str, int] | None = None) -> dict:
    """Summary of a run against our simulated plant.

    Without the plant's log (the plant was killed) the controller's view stands in
    for the true state, as against an external driver; without the controller's log
    only the safety report and the names of the missing logs remain.
    """
    expected = ['plant', 'reference', 'controller'] + (
        ['observer'] if cfg.law.uses_velocity_estimate else [])
    missing = [n for n in expected if load_node_log(run_dir, n) is None]
    plant_log, ctrl_log = load_node_log(run_dir, 'plant'), load_node_log(run_dir, 'controller')
    rejected = _rejected(run_dir, node_names)
    if ctrl_log is None:
        summary = {'mode': cfg.run.mode, 'scenario': cfg.run.scenario, 'clock': args.clock,
                   'stable': False}
    elif plant_log is None:
        summary = _from_controller(args, cfg, ctrl_log, wall_time_s=0.0,
                                   messages_rejected=rejected)
    else:
        (plant, plant_stats), (ctrl, _) = plant_log, ctrl_log
        ticks = int(plant_stats['ticks_completed'])
        uses_observer = cfg.law.uses_velocity_estimate
        traj, without_command = assemble_trajectory(plant, ctrl, ticks, uses_observer,
                                                    hold_missing=args.clock == 'wall')
        summary = compute_summary(traj, cfg.run, clock=args.clock,
                                  wall_time_s=float(plant_stats['run_wall_s']),
                                  uses_observer=uses_observer)
        summary['timing'] = timing_summary(plant_stats, messages_rejected=rejected,
                                           ticks_without_command=without_command)
        if ticks < cfg.ticks:
            summary['stable'] = False
            summary['incomplete'] = f'{ticks} of {cfg.ticks} ticks'
    summary['safety'] = _safety(run_dir, node_names)
    _start_move(summary, ctrl_log)
    if missing:
        summary['stable'] = False
        summary['incomplete'] = (f'no log from {", ".join(missing)} (killed before it wrote '
                                 f'it); summarized from the others')
        summary['missing_logs'] = missing
    if teardown_hangs:
        summary['teardown_hangs'] = dict(teardown_hangs)
    return summary


def summarize_external(args, cfg, run_dir: Path, node_names: list[str],
                       wall_time_s: float) -> dict:
    """Summary of a run against an external driver: from the controller's log."""
    ctrl_log = load_node_log(run_dir, 'controller')
    if ctrl_log is None:
        raise RuntimeError('no log from controller; cannot summarize')
    summary = _from_controller(args, cfg, ctrl_log, wall_time_s,
                               messages_rejected=_rejected(run_dir, node_names))
    summary['plant'] = 'external'
    summary['safety'] = _safety(run_dir, node_names)
    _start_move(summary, ctrl_log)
    return summary


def _start_move(summary: dict, ctrl_log) -> None:
    """The wall clock's gentle start (rehab_controller.reentry): the move from the
    measured arm to the reference, its peak torque and speed (the controller's view)."""
    move = ctrl_log[1].get('start_move') if ctrl_log is not None else None
    if move is not None:
        summary['start_move'] = move


def _from_controller(args, cfg, ctrl_log, wall_time_s: float, messages_rejected: int) -> dict:
    """The controller's view alone: measured positions stand in for the true ones."""
    ctrl, ctrl_stats = ctrl_log
    if 'computed' not in ctrl:        # it ended before time started (a failed start-up)
        raise RuntimeError('the controller logged no tick')
    traj = trajectory_from_controller(ctrl, cfg.dt_s)
    if len(traj.t_s) < 2:
        raise RuntimeError('the controller received no measurements')
    summary = compute_summary(traj, cfg.run, clock=args.clock, wall_time_s=wall_time_s,
                              uses_observer=False)
    without_command = int(len(ctrl['computed']) - np.count_nonzero(ctrl['computed']))
    summary['timing'] = timing_summary(None, messages_rejected=messages_rejected,
                                       ticks_without_command=without_command,
                                       latency_ms=ctrl_stats['latency_ms'])
    return summary


def _safety(run_dir: Path, node_names: list[str]) -> dict:
    """The summary's ``safety`` object from the nodes' end-of-run statistics."""
    # per node, also with --composed (one process, one log per node)
    names = dict.fromkeys([*NODE_NAMES, *node_names])
    stats = {name: (load_node_log(run_dir, name) or ({}, {}))[1] for name in names}
    rejected = {name: s.get('rejected', {}) for name, s in stats.items()}
    others = {name: s for name, s in stats.items() if name not in ('controller', 'plant')}
    return safety_report(stats.get('controller'), stats.get('plant'), rejected, others)


def table_view(summary: dict) -> dict:
    """The summary as the table shows it: the safety object by its counts."""
    view = {k: v for k, v in summary.items() if k not in ('safety', 'outages')}
    if summary.get('outages'):       # one line each below the table (describe_outages)
        view['outages'] = len(summary['outages'])
    s = summary.get('safety')
    if s is not None:
        view['safety'] = {
            'verdict': s['verdict'], 'estops': s['estops'], 'safe_stops': len(s['safe_stops']),
            'watchdog_trips': s['watchdog_trips'], 'clamped_commands': s['clamped_commands'],
            'rejected': {n: sum(t.values()) for n, t in s['rejected'].items()}}
        if any(s.get('estop_resets_refused', {}).values()):
            view['safety']['estop_resets_refused'] = s['estop_resets_refused']
        if any(s.get('late_samples', {}).values()):
            view['safety']['late_samples'] = s['late_samples']
        for key in ('second_publishers', 'counted'):
            if s.get(key):
                view['safety'][key] = s[key]
    return view


def _rejected(run_dir: Path, node_names: list[str]) -> int:
    total = 0
    # per node, also when several share a process (--composed)
    for name in dict.fromkeys([*GRAPH_NODES, *node_names]):
        log = load_node_log(run_dir, name)
        if log is not None:
            total += sum(log[1].get('rejected', {}).values())
    return int(total)
