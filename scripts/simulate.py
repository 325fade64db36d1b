#!/usr/bin/env python3
"""Offline closed loop: the paper's controllers on the simulated robot, no ROS.

Built from exactly the core code the nodes wrap (rehab_closed_loop.loop), so it
is the reference the lockstep graph must reproduce.  Example:

    .venv/bin/python scripts/simulate.py --mode output_feedback --scenario circle \
        --summary-json results/of.json --out results/of
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rehab_analysis.summary import format_summary_table
from rehab_bringup.cli import add_run_arguments, load_config_or_exit, write_summary_json
from rehab_bringup.progress import Progress
from rehab_closed_loop.loop import ClosedLoop


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    add_run_arguments(parser)
    parser.add_argument('--out', type=Path, metavar='DIR',
                        help='write trajectory.npz, summary.json and the figures here')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    cfg = load_config_or_exit(args)
    loop = ClosedLoop(cfg)
    progress = None
    if not args.quiet:
        bar = Progress(cfg.run.duration_s, label=f'[{cfg.run.mode}/{cfg.run.scenario}] ')

        def progress(k, total, rec):
            error = float(np.linalg.norm(rec.true_position_rad - rec.reference.position_rad))
            bar.update(k * cfg.dt_s, error)
    traj, summary = loop.run(progress=progress)
    if not args.quiet:
        bar.done()
    print(f'offline run: {cfg.run.mode} / {cfg.run.scenario} / gains {cfg.run.gains}, '
          f'latency {cfg.run.latency_ms} ms')
    print(format_summary_table(summary))
    write_summary_json(summary, args.summary_json)
    if args.out is not None:
        from rehab_analysis.figures import write_figures
        args.out.mkdir(parents=True, exist_ok=True)
        traj.save(args.out / 'trajectory.npz')
        write_summary_json(summary, args.out / 'summary.json')
        paths = write_figures({cfg.run.mode: traj}, args.out,
                              f'{cfg.run.mode}, {cfg.run.scenario}, {cfg.run.gains} gains')
        print(f'wrote {args.out / "trajectory.npz"} and {len(paths)} figures in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
