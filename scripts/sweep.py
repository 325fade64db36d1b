#!/usr/bin/env python3
"""Parameter sweep: one offline run per design point and seed, one table row per run.

    .venv/bin/python scripts/sweep.py config/sweeps/latency_payload.yaml \
        --out results/sweeps/latency_payload --duration 10 --workers 2

The spec (rehab_sweep/spec.py) names the base config, the axes and the design; it is
validated, every point by the config schema, before any run.  The rows go to
DIR/part-*.parquet as batches finish (DIR/runs.csv too with --csv); the maps and
DIR/index.html are drawn at the end.  In process by default (the batched engine),
``--workers N`` on a Dask LocalCluster, ``--scheduler tcp://HOST:PORT`` on a cluster.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import sys
from pathlib import Path

# one BLAS thread per process (see simulate.py); the Dask workers inherit it
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from rehab_config.errors import ConfigError  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='sweep.py', description=__doc__.split('\n')[0])
    parser.add_argument('spec', type=Path, help='sweep spec (YAML), e.g. config/sweeps/*.yaml')
    parser.add_argument('--out', type=Path, required=True, metavar='DIR',
                        help='table (DIR/*.parquet), figures and index.html go here')
    parser.add_argument('--limit', type=int, metavar='N',
                        help='only the first N points of the design (each with its seeds)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='simulated seconds per run, instead of the spec\'s')
    parser.add_argument('--config', type=Path, action='append', default=[], metavar='FILE',
                        help='ROS 2 parameter file layered over the spec\'s config files '
                             '(repeatable, later files win); the spec\'s set and axes win '
                             'over it')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, metavar='N',
                       help='run on a Dask LocalCluster of N worker processes')
    where.add_argument('--scheduler', metavar='ADDR',
                       help='run on the Dask cluster at this address (tcp://HOST:PORT)')
    parser.add_argument('--resume', action='store_true',
                        help='continue the sweep in DIR: skip the runs it already has')
    parser.add_argument('--csv', action='store_true', help='also write DIR/runs.csv')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.limit is not None and args.limit < 1:
        parser.error('--limit: expected at least 1')
    if args.workers is not None and args.workers < 1:
        parser.error('--workers: expected at least 1')
    if args.duration is not None and not args.duration > 0:
        parser.error('--duration: expected a positive number of seconds')
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    from rehab_sweep.execute import DaskCluster, InProcess, SweepProgress, run_sweep
    from rehab_sweep.spec import load_sweep
    from rehab_sweep.table import write_csv
    try:
        sweep = load_sweep(args.spec, duration_s=args.duration, limit=args.limit,
                           config_files=args.config)
    except (ConfigError, OSError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    where = ('in process' if args.workers is None and args.scheduler is None
             else f'Dask LocalCluster, {args.workers} workers' if args.workers
             else f'Dask scheduler {args.scheduler}')
    print(f'sweep {args.spec}: {len(sweep.points)} points x {len(sweep.seeds)} seeds = '
          f'{sweep.runs} runs of {sweep.configs[0].run.duration_s:g} s, {where}')
    backend = (InProcess() if args.workers is None and args.scheduler is None
               else DaskCluster(workers=args.workers, scheduler=args.scheduler))
    try:
        result = run_sweep(sweep, args.out, backend, resume=args.resume,
                           progress=SweepProgress(sweep.runs))
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    finally:
        backend.close()
    print(f'{result["ran"]} runs in {result["tasks"]} batches, {result["wall_s"]:.1f} s '
          f'({result["skipped"]} already done); table {args.out}/part-*.parquet')
    from rehab_sweep.table import read_table
    stable = read_table(args.out).column('stable').to_pylist()
    print(f'stable: {sum(map(bool, stable))} of {len(stable)} runs')
    if args.csv:
        print(f'wrote {write_csv(args.out)}')
    from rehab_sweep.maps import write_maps
    print(f'wrote {write_maps(sweep, args.out)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
