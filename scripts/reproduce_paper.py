#!/usr/bin/env python3
"""Reproduce the paper's simulation study: 3 laws x 3 scenarios, one HTML report.

    .venv/bin/python scripts/reproduce_paper.py                      # ROS 2 graph, 40 s
    .venv/bin/python scripts/reproduce_paper.py --engine offline     # same numbers, fast
    .venv/bin/python scripts/reproduce_paper.py --engine offline --duration 2 --out /tmp/p

Runs the model-based law (21), NN state feedback (23) and NN output feedback (42)
with the paper's gains on the circle, mass-change and step scenarios.  With
``--engine graph`` (default) each run goes through ``scripts/bringup.py`` in
lockstep as separate processes, in its own ROS domain, recorded with ``--record``
(bags under ``OUT/bags``), and the figures are drawn from the bags; with
``--engine offline`` the runs use rehab_closed_loop.loop.ClosedLoop directly
(the lockstep graph reproduces it bit for bit).  The report (``OUT/report.html``)
overlays the three laws in each figure as the paper does (Figs. 3-15), tabulates our
numbers, checks each of the paper's claims against them (met / not met), and lists
every assumption made where the paper is silent.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from rehab_analysis.summary import Trajectory

ROOT = Path(__file__).resolve().parents[1]
MODES = ('model_based', 'state_feedback', 'output_feedback')
SCENARIOS = ('circle', 'mass_change', 'step')


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'reproduce_paper',
                        metavar='DIR', help='output directory (default results/reproduce_paper)')
    parser.add_argument('--engine', choices=('graph', 'offline'), default='graph',
                        help='graph: the ROS 2 node graph in lockstep, recorded (default); '
                             'offline: the closed loop in this process')
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated seconds per run (default 40, as the paper)')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help='error metrics over t >= S (default 5, or duration/4 if shorter)')
    parser.add_argument('--seed', type=int, default=0, metavar='N')
    parser.add_argument('--domain-id', type=int, default=80, metavar='N',
                        help='graph engine: run i (from 0) uses ROS_DOMAIN_ID N + i '
                             '(default 80)')
    parser.add_argument('--composed', action='store_true',
                        help='graph engine: run the nodes in one process (faster)')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS),
                        help='comma-separated subset (default all three)')
    parser.add_argument('--modes', default=','.join(MODES),
                        help='comma-separated subset (default all three)')
    args = parser.parse_args(argv)
    if args.settle is None:
        args.settle = 5.0 if args.duration > 10.0 else args.duration / 4.0
    args.scenarios = [s for s in args.scenarios.split(',') if s]
    args.modes = [m for m in args.modes.split(',') if m]
    bad = [m for m in args.modes if m not in MODES]
    if bad:
        parser.error(f'--modes: unknown {bad}; expected some of {list(MODES)}')
    if not 0 <= args.domain_id <= 101 - 9:
        parser.error('--domain-id: expected 0..92 (nine consecutive ids are used)')
    if args.duration <= 1.0:
        parser.error('--duration: expected more than 1 s (the torque range starts at 1 s)')
    return args


def run_args(args, mode: str, scenario: str) -> list[str]:
    return ['--mode', mode, '--scenario', scenario, '--duration', str(args.duration),
            '--settle', str(args.settle), '--gains', 'paper', '--seed', str(args.seed)]


# ------------------------------------------------------------------- engines
def run_offline(args, mode: str, scenario: str, run_dir: Path) -> tuple[Trajectory, dict, dict]:
    from rehab_bringup.cli import add_run_arguments, config_from_args
    from rehab_closed_loop.loop import ClosedLoop
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    cfg = config_from_args(parser.parse_args(run_args(args, mode, scenario)))
    traj, summary = ClosedLoop(cfg).run()
    run_dir.mkdir(parents=True, exist_ok=True)
    traj.save(run_dir / 'trajectory.npz')
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    return traj, summary, {}


def run_graph(args, mode: str, scenario: str, run_dir: Path, bag: Path, domain_id: int
              ) -> tuple[Trajectory, dict, dict]:
    from rehab_recording.bag import read_bag, summary_from_bag, trajectory_from_bag
    if run_dir.exists():
        shutil.rmtree(run_dir)
    if bag.exists():                 # our own output of an earlier run: replace it
        shutil.rmtree(bag)
    run_dir.mkdir(parents=True)
    bag.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), *run_args(args, mode, scenario),
           '--quiet', '--domain-id', str(domain_id), '--run-dir', str(run_dir),
           '--record', str(bag), '--summary-json', str(run_dir / 'summary.json')]
    if args.composed:
        cmd.append('--composed')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with (run_dir / 'bringup.out').open('w') as out:
        result = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    if result.returncode != 0 or not (run_dir / 'summary.json').exists():
        tail = (run_dir / 'bringup.out').read_text().strip().splitlines()[-5:]
        raise RuntimeError(f'bringup exited with {result.returncode}: ' + ' | '.join(tail))
    live = json.loads((run_dir / 'summary.json').read_text())
    run = read_bag(bag)
    traj, info = trajectory_from_bag(run)
    from_bag = summary_from_bag(run, traj, info)
    same = _same_summary(live, from_bag)
    return traj, live, {'bag': bag, 'bag_equals_live': same,
                        'dropped': (live.get('recording') or {}).get('dropped'),
                        'bag_bytes': (live.get('recording') or {}).get('bytes')}


def _same_summary(a: dict, b: dict, rel: float = 1e-9) -> bool:
    def eq(x, y) -> bool:
        if isinstance(x, float) and isinstance(y, float):
            return x == y or abs(x - y) <= rel * max(abs(x), abs(y))
        if isinstance(x, list) and isinstance(y, list):
            return len(x) == len(y) and all(eq(p, q) for p, q in zip(x, y, strict=True))
        if isinstance(x, dict) and isinstance(y, dict):
            return x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x)
        return x == y
    return all(k in b and eq(a[k], b[k]) for k in a if k != 'timing')


# ---------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse_args(argv)
    from rehab_config.schema import load_config
    try:
        cfg = load_config()
    except Exception as err:
        print(f'error: invalid configuration: {err}', file=sys.stderr)
        return 2
    unknown = [s for s in args.scenarios if s not in cfg.scenarios]
    if unknown:
        print(f'error: unknown scenario {unknown[0]!r} (known: {sorted(cfg.scenarios)})',
              file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    plan = [(s, m) for s in args.scenarios for m in args.modes]
    results: dict[tuple[str, str], dict] = {}
    started = time.perf_counter()
    print(f'reproduce_paper: {len(plan)} runs of {args.duration:g} s, engine {args.engine}, '
          f'output in {out}', flush=True)
    failures = 0
    for i, (scenario, mode) in enumerate(plan, 1):
        label = f'[{i}/{len(plan)}] {mode} / {scenario}'
        print(f'{label} ...', end='', flush=True)
        t0 = time.perf_counter()
        name = f'{scenario}_{mode}'
        try:
            if args.engine == 'offline':
                traj, summary, extra = run_offline(args, mode, scenario, out / 'runs' / name)
            else:
                traj, summary, extra = run_graph(args, mode, scenario, out / 'runs' / name,
                                                 out / 'bags' / name, args.domain_id + i - 1)
        except (RuntimeError, OSError, ValueError) as err:
            failures += 1
            print(f' FAILED after {time.perf_counter() - t0:.1f} s: {err}', flush=True)
            continue
        results[(scenario, mode)] = {'traj': traj, 'summary': summary, **extra}
        note = '' if summary.get('stable') else ' (not stable)'
        if extra.get('bag_equals_live') is False:
            note += ' (bag summary differs from the live one)'
        print(f' done in {time.perf_counter() - t0:.1f} s{note}', flush=True)
    if not results:
        print('reproduce_paper: no run succeeded; no report', file=sys.stderr)
        return 1
    from rehab_analysis.report import write_paper_report
    report = write_paper_report(out, results, cfg, args)
    (out / 'results.json').write_text(json.dumps([
        {'scenario': scenario, 'mode': mode, 'summary': r['summary'],
         **{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()
            if k not in ('traj', 'summary')}}
        for (scenario, mode), r in results.items()], indent=2) + '\n')
    print(f'reproduce_paper: {len(results)} runs in {time.perf_counter() - started:.0f} s; '
          f'report {report}')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
