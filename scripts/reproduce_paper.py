#!/usr/bin/env python3
"""Reproduce the paper's simulation study: 3 laws x 3 scenarios, one HTML report.

    .venv/bin/python scripts/reproduce_paper.py                   # offline: ~30 s of CPU
    .venv/bin/python scripts/reproduce_paper.py --engine graph    # the ROS 2 graph: minutes
    .venv/bin/python scripts/reproduce_paper.py --engine offline --duration 2 --out /tmp/p

Runs the model-based law (21), NN state feedback (23) and NN output feedback (42)
with the paper's gains on the circle, mass-change and step scenarios.  With
``--engine graph`` each run goes through ``scripts/bringup.py`` in
lockstep as separate processes, in its own ROS domain, recorded with ``--record``
(bags under ``OUT/bags``), and the figures are drawn from the bags; with
``--engine offline`` (default) the runs use rehab_closed_loop.loop.ClosedLoop directly
(the lockstep graph reproduces it bit for bit).  The report (``OUT/report.html``)
overlays the three laws in each figure as the paper does (Figs. 3-15), tabulates our
numbers, checks each of the paper's claims against them (met / not met), and lists
every assumption made where the paper is silent.

With ``--seeds N`` (offline engine) every (network profile, scenario, law) runs as one
batch over the seeds --seed .. --seed+N-1 and the report adds the seed study: rms
error and torque range as mean +- 95 % interval, the claims judged on every seed, the
network's torque share, the recovery after the mass change, and one error-envelope
figure per scenario with the profiles side by side (rehab_analysis.seed_study):

    .venv/bin/python scripts/reproduce_paper.py --engine offline --seeds 20 \
        --networks paper,learning --out results/reproduce_paper

The figures and claims of the main part are those of the first profile's first seed
(`paper` by default: the paper's network).
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rehab_analysis.summary import Trajectory, summary_differences
from rehab_bringup.cli import default_settle_s

ROOT = Path(__file__).resolve().parents[1]
MODES = ('model_based', 'state_feedback', 'output_feedback')
SCENARIOS = ('circle', 'mass_change', 'step')


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'reproduce_paper',
                        metavar='DIR', help='output directory (default results/reproduce_paper)')
    parser.add_argument('--engine', choices=('graph', 'offline'), default='offline',
                        help='offline (default): the closed loop in this process, about half '
                             'a minute of CPU for the nine runs; graph: each run as the ROS 2 '
                             'node graph in lockstep, recorded, at about real time or slower: '
                             'several minutes for the nine 40 s runs')
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated seconds per run (default 40, as the paper)')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help='error metrics over t >= S (default min(5, duration/4))')
    parser.add_argument('--seed', type=int, default=0, metavar='N')
    parser.add_argument('--seeds', type=int, default=None, metavar='N',
                        help='offline engine: run the seeds --seed .. --seed+N-1 as one batch '
                             'per run and add the seed study to the report')
    parser.add_argument('--network', default=None, metavar='NAME',
                        help='RBF network profile of the runs (paper or learning); same as '
                             '--networks NAME')
    parser.add_argument('--networks', default='paper', metavar='LIST',
                        help='comma-separated network profiles; the main report uses the '
                             'first, the seed study all (default paper)')
    parser.add_argument('--domain-id', type=int, default=80, metavar='N',
                        help='graph engine: run i (from 0) uses ROS_DOMAIN_ID N + i '
                             '(default 80)')
    parser.add_argument('--composed', action='store_true',
                        help='graph engine: run the nodes in one process (faster)')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS),
                        help='comma-separated subset (default all three)')
    parser.add_argument('--modes', default=','.join(MODES),
                        help='comma-separated subset (default all three)')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.settle is None:
        args.settle = default_settle_s(args.duration)
    args.scenarios = [s for s in args.scenarios.split(',') if s]
    args.modes = [m for m in args.modes.split(',') if m]
    args.networks = ([args.network] if args.network is not None
                     else [n for n in args.networks.split(',') if n])
    if not args.networks:
        parser.error('--networks: expected at least one profile')
    if args.seeds is not None and (args.seeds < 1 or args.engine != 'offline'):
        parser.error('--seeds: expected N >= 1, with --engine offline')
    bad = [m for m in args.modes if m not in MODES]
    if bad:
        parser.error(f'--modes: unknown {bad}; expected some of {list(MODES)}')
    if not 0 <= args.domain_id <= 101 - 9:
        parser.error('--domain-id: expected 0..92 (nine consecutive ids are used)')
    if args.duration <= 1.0:
        parser.error('--duration: expected more than 1 s (the torque range starts at 1 s)')
    return args


def run_args(args, mode: str, scenario: str, network: str | None = None) -> list[str]:
    return ['--mode', mode, '--scenario', scenario, '--duration', str(args.duration),
            '--settle', str(args.settle), '--gains', 'paper', '--seed', str(args.seed),
            '--network', network or args.networks[0]]


def run_config(args, mode: str, scenario: str, network: str):
    from rehab_bringup.cli import add_run_arguments, config_from_args
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    return config_from_args(parser.parse_args(run_args(args, mode, scenario, network)))


# ------------------------------------------------------------------- engines
def run_offline(args, mode: str, scenario: str, run_dir: Path) -> tuple[Trajectory, dict, dict]:
    from rehab_closed_loop.loop import ClosedLoop
    cfg = run_config(args, mode, scenario, args.networks[0])
    traj, summary = ClosedLoop(cfg).run()
    save_run(run_dir, traj, summary)
    return traj, summary, {}


def save_run(run_dir: Path, traj: Trajectory, summary: dict) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    traj.save(run_dir / 'trajectory.npz')
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')


def run_seed_study(args, cfg, plan, out: Path) -> tuple[dict, list]:
    """Every (profile, scenario, law) as one batch over the seeds; returns the main
    results (first profile, first seed) and the report section."""
    from rehab_analysis.report import evaluate_claims, figure_html
    from rehab_analysis.seed_study import SeedStudy, seed_study_html
    from rehab_closed_loop.batch import BatchLoop, seed_configs
    seeds = list(range(args.seed, args.seed + args.seeds))
    periods = {name: 2 * math.pi / sc.frequency_radps for name, sc in cfg.scenarios.items()
               if sc.reference == 'circle' and sc.frequency_radps > 0}
    mass_change = {name: (sc.mass_change_time_s, periods[name])
                   for name, sc in cfg.scenarios.items()
                   if sc.has_mass_change and name in periods}
    studies: dict = {}
    claims: dict = {}
    results: dict = {}
    total = len(plan) * len(args.networks)
    i = 0
    for network in args.networks:
        batches = {}
        for scenario, mode in plan:
            i += 1
            print(f'[{i}/{total}] {mode} / {scenario} / {network} network x {len(seeds)} '
                  f'seeds ...', end='', flush=True)
            t0 = time.perf_counter()
            cfgs = seed_configs(run_config(args, mode, scenario, network), seeds)
            with np.errstate(over='ignore', invalid='ignore'):
                trajs, summaries = BatchLoop(cfgs).run()
            batches[(scenario, mode)] = (trajs, summaries)
            studies[(network, scenario, mode)] = SeedStudy(
                network, scenario, mode, seeds, trajs, summaries, args.settle,
                mass_change.get(scenario))
            if network == args.networks[0]:
                results[(scenario, mode)] = {'traj': trajs[0], 'summary': summaries[0],
                                             'seeds': studies[(network, scenario, mode)]}
                save_run(out / 'runs' / f'{scenario}_{mode}', trajs[0], summaries[0])
            stable = sum(bool(s['stable']) for s in summaries)
            print(f' done in {time.perf_counter() - t0:.1f} s ({stable}/{len(seeds)} stable)',
                  flush=True)
        # the claims, judged on every seed
        counts = None
        for b in range(len(seeds)):
            per_seed = {key: {'traj': trajs[b], 'summary': summaries[b]}
                        for key, (trajs, summaries) in batches.items()}
            verdicts = evaluate_claims(per_seed, args.settle,
                                       float(cfg.run.stability_error_bound_rad), periods)
            if counts is None:
                counts = [{'claim': c['claim'], 'met': 0, 'evaluated': 0} for c in verdicts]
            for c, v in zip(counts, verdicts, strict=True):
                c['met'] += v['met'] is True
                c['evaluated'] += v['met'] is not None
        claims[network] = counts
        del batches
    section = seed_study_html(studies, claims, args.networks, out / 'figures', mass_change,
                              figure_html)
    (out / 'seed_study.json').write_text(json.dumps({
        'seeds': seeds, 'networks': args.networks, 'claims': claims,
        'runs': [{'network': net, 'scenario': sc, 'mode': mode,
                  'summaries': st.summaries,
                  'nn_share': st.share.tolist(),
                  'mass_change_recovery': None if st.recovery is None
                  else st.recovery.tolist()}
                 for (net, sc, mode), st in studies.items()]}, indent=1) + '\n')
    title = (f'Seed study: {len(seeds)} seeds, profiles '
             + ', '.join(args.networks))
    return results, [(title, section)]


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
    same = not summary_differences(live, from_bag, skip=('timing',))
    return traj, live, {'bag': bag, 'bag_equals_live': same,
                        'dropped': (live.get('recording') or {}).get('dropped'),
                        'bag_bytes': (live.get('recording') or {}).get('bytes')}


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
    runs = len(plan) * (len(args.networks) * args.seeds if args.seeds else 1)
    print(f'reproduce_paper: {runs} runs of {args.duration:g} s, engine {args.engine}, '
          f'networks {",".join(args.networks)}, output in {out}', flush=True)
    failures = 0
    sections: list = []
    if args.seeds is not None:
        results, sections = run_seed_study(args, cfg, plan, out)
        plan = []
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
    report = write_paper_report(out, results, cfg, args, sections)
    (out / 'results.json').write_text(json.dumps([
        {'scenario': scenario, 'mode': mode, 'summary': r['summary'],
         **{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()
            if k not in ('traj', 'summary', 'seeds')}}
        for (scenario, mode), r in results.items()], indent=2, default=str) + '\n')
    print(f'reproduce_paper: {runs if args.seeds else len(results)} runs in '
          f'{time.perf_counter() - started:.0f} s; '
          f'report {report}')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
