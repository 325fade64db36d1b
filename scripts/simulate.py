#!/usr/bin/env python3
"""Offline closed loop: the paper's controllers on the simulated robot, no ROS.

Built from exactly the core code the nodes wrap (rehab_closed_loop.loop), so it
is the reference the lockstep graph must reproduce.  Example:

    .venv/bin/python scripts/simulate.py --mode output_feedback --scenario circle \
        --summary-json results/of.json --out results/of

``--plant mujoco`` drives the MuJoCo arm (rehab_mujoco) instead of the closed-form one,
with the effects of ``--effects`` (ideal or realistic; docs/guides/mujoco.md).

With ``--seeds N`` the seeds --seed .. --seed+N-1 run as one batch
(rehab_closed_loop.batch; each run equals the single run of its seed within 1e-9
absolute in every logged value), and
--summary-json holds {"runs": [one summary per seed], "mean": {...}, "ci95": {...}}.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import sys
from pathlib import Path

# Every BLAS call of the offline engine is far below OpenBLAS's threading threshold
# (rehab_controller/rbf.py keeps the batch's GEMMs there), so its thread pool only costs
# start-up CPU (~0.06 s of each process, measured); it must be set before numpy loads.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
# pydantic looks for plugins in the entry points of every installed distribution (some
# hundred here, the ROS wheels) when it builds its first validator; the project has none.
os.environ.setdefault('PYDANTIC_DISABLE_PLUGINS', '__all__')

from rehab_bringup.cli import (  # noqa: E402
    add_run_arguments,
    add_settle_note,
    load_config_or_exit,
    write_summary_json,
)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    add_run_arguments(parser)
    parser.add_argument('--plant', choices=('sim', 'mujoco'), default='sim',
                        help='sim: the closed-form arm (default); mujoco: the MuJoCo arm of '
                             'the URDF, with --effects')
    parser.add_argument('--seeds', type=int, metavar='N',
                        help='run the seeds plant.seed .. plant.seed+N-1 (--seed) as one '
                             'batch')
    parser.add_argument('--out', type=Path, metavar='DIR',
                        help='write trajectory.npz, summary.json and the figures here '
                             '(with --seeds: one seed_<n>/ directory per seed, no figures)')
    parser.add_argument('--workers', type=int, default=1, metavar='N',
                        help='with --seeds: split the batch over a Dask LocalCluster of N '
                             'processes (the machine has 2 cores; default 1)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.seeds is not None and args.seeds < 1:
        parser.error('--seeds: expected at least 1')
    if args.workers < 1:
        parser.error(f'--workers: expected at least 1 process, got {args.workers}')
    return args


def run_single(args, cfg) -> int:
    import numpy as np

    from rehab_analysis.summary import format_summary_table
    from rehab_closed_loop.loop import ClosedLoop
    from rehab_closed_loop.plants import build_plant
    loop = ClosedLoop(cfg, plant=build_plant(cfg, args.plant))
    progress = None
    if not args.quiet:
        from rehab_bringup.progress import Progress
        bar = Progress(cfg.run.duration_s, label=f'[{cfg.run.mode}/{cfg.run.scenario}] ')

        def progress(k, total, rec):
            error = float(np.linalg.norm(np.subtract(rec.true_position_rad,
                                                     rec.reference.position_rad)))
            bar.update(k * cfg.dt_s, error)
    traj, summary = loop.run(progress=progress)
    add_settle_note(summary, args, cfg)
    if not args.quiet:
        bar.done()
    plant = ('simulated' if args.plant == 'sim'
             else f'MuJoCo, effects {cfg.plant.mujoco.effects}')
    print(f'offline run: {cfg.run.mode} / {cfg.run.scenario} / gains {cfg.run.gains}, '
          f'latency {cfg.run.latency_ms} ms, plant {plant}')
    print(format_summary_table(summary))
    write_summary_json(summary, args.summary_json)
    if args.out is not None:
        from rehab_analysis.figures import write_figures
        args.out.mkdir(parents=True, exist_ok=True)
        traj.save(args.out / 'trajectory.npz')
        write_summary_json(summary, args.out / 'summary.json')
        paths = write_figures({cfg.run.mode: traj}, args.out,
                              f'{cfg.run.mode}, {cfg.run.scenario}, {cfg.run.gains} gains',
                              scenario=cfg.run.scenario)
        from rehab_mujoco.animation import write_arm_animation
        paths.append(write_arm_animation(
            traj.t_s, traj.position_rad, traj.reference_rad, cfg.robot, args.out / 'arm.gif',
            f'{cfg.run.mode}, {cfg.run.scenario}, plant {args.plant}: the last period'))
        print(f'wrote {args.out / "trajectory.npz"}, {len(paths) - 1} figures and arm.gif '
              f'in {args.out}')
    return 0


def run_seeds(args, cfg) -> int:
    import numpy as np

    from rehab_closed_loop.batch import BatchLoop, seed_configs
    seeds = list(range(cfg.plant.seed, cfg.plant.seed + args.seeds))
    if args.plant == 'mujoco':
        return run_seeds_one_by_one(args, cfg, seeds)
    if args.workers > 1:
        import time

        from rehab_sweep.execute import run_split_batch
        start = time.perf_counter()
        trajs, summaries = run_split_batch(seed_configs(cfg, seeds), workers=args.workers,
                                           keep_trajectories=args.out is not None)
        return report_seeds(args, cfg, seeds, trajs, summaries,
                            time.perf_counter() - start)
    batch = BatchLoop(seed_configs(cfg, seeds))
    progress = None
    if not args.quiet:
        from rehab_bringup.progress import Progress
        bar = Progress(cfg.run.duration_s,
                       label=f'[{cfg.run.mode}/{cfg.run.scenario} x{len(seeds)} seeds] ')

        def progress(k, total, log, row):
            error = log['position_rad'][row] - batch.reference[0][row]
            bar.update(k * cfg.dt_s, float(np.max(np.linalg.norm(error, axis=1))))
    trajs, summaries = batch.run(progress=progress, keep_trajectories=args.out is not None)
    if not args.quiet:
        bar.done()
    return report_seeds(args, cfg, seeds, trajs, summaries, batch.wall_time_s)


def run_seeds_one_by_one(args, cfg, seeds) -> int:
    """The MuJoCo plant has no batched engine: one ClosedLoop per seed, in turn."""
    import time

    from rehab_closed_loop.batch import seed_configs
    from rehab_closed_loop.loop import ClosedLoop
    from rehab_closed_loop.plants import build_plant
    start = time.perf_counter()
    trajs, summaries = [], []
    for seed_cfg in seed_configs(cfg, seeds):
        traj, summary = ClosedLoop(seed_cfg, plant=build_plant(seed_cfg, 'mujoco')).run()
        trajs.append(traj)
        summaries.append(summary)
    return report_seeds(args, cfg, seeds, trajs, summaries, time.perf_counter() - start)


def report_seeds(args, cfg, seeds, trajs, summaries, wall_s: float) -> int:
    from rehab_analysis.stats import seed_statistics
    stats = seed_statistics(summaries)
    print(f'offline batch: {cfg.run.mode} / {cfg.run.scenario} / gains {cfg.run.gains} / '
          f'network {cfg.run.network}, latency {cfg.run.latency_ms} ms, seeds '
          f'{seeds[0]}..{seeds[-1]}, {wall_s:.2f} s wall for the batch '
          f'({args.workers} process{"es" if args.workers > 1 else ""})')
    stable = sum(bool(s['stable']) for s in summaries)
    print(f'  stable: {stable} of {len(summaries)}')
    for key in ('rms_error_rad', 'max_abs_error_rad', 'torque_min_nm', 'torque_max_nm',
                'weight_norm_final'):
        mean, half = stats['mean'].get(key), stats['ci95'].get(key)
        if mean is None:
            continue
        cells = ', '.join('n/a' if m is None else f'{m:.4g}' if h is None
                          else f'{m:.4g} +- {h:.2g}' for m, h in zip(mean, half, strict=True))
        print(f'  {key:<20} [{cells}]  (mean +- 95 % interval)')
    write_summary_json(stats, args.summary_json)
    if args.out is not None:
        for seed, traj, summary in zip(seeds, trajs, summaries, strict=True):
            d = args.out / f'seed_{seed}'
            d.mkdir(parents=True, exist_ok=True)
            traj.save(d / 'trajectory.npz')
            write_summary_json(summary, d / 'summary.json')
        write_summary_json(stats, args.out / 'summary.json')
        print(f'wrote {len(seeds)} seed directories and summary.json in {args.out}')
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    cfg = load_config_or_exit(args)
    if args.seeds is None:
        return run_single(args, cfg)
    return run_seeds(args, cfg)


if __name__ == '__main__':
    sys.exit(main())
