#!/usr/bin/env python3
"""Reproduce the paper's simulation study: 3 laws x 3 scenarios, one HTML report.

    .venv/bin/python scripts/reproduce_paper.py                   # offline: ~30 s of CPU
    .venv/bin/python scripts/reproduce_paper.py --engine graph    # the ROS 2 graph: minutes
    .venv/bin/python scripts/reproduce_paper.py --engine offline --duration 2 --out /tmp/p

Runs the model-based law (21), NN state feedback (23) and NN output feedback (42)
with the gains of run.gains (the paper's, unless a ``--config`` file says otherwise) on
the circle, mass-change and step scenarios.  Each run's config is config/, then the
``--config`` files in order, then the flags typed, then the run's law and scenario.  With
``--engine graph`` each run goes through ``scripts/bringup.py`` in
lockstep as separate processes, in its own ROS domain, recorded with ``--record``
(bags under ``OUT/bags``), and the figures are drawn from the bags; with
``--engine offline`` (default) the runs use rehab_closed_loop.loop.ClosedLoop directly
(the lockstep graph reproduces it bit for bit).  The report (``OUT/report.html``)
overlays the three laws in each figure as the paper does (Figs. 3-15), tabulates our
numbers, checks each of the paper's claims against them (met / not met), and lists
every assumption made where the paper is silent.  The baselines (``--baselines``: every
other law of the config's ``laws`` table, by default PID, computed torque and
Slotine-Li) run on the same scenarios with the same engine, and each claim says whether
the NN laws do better than the best of them, equal or worse.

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
from rehab_bringup.cli import add_config_argument, config_tree
from rehab_config.errors import ConfigError
from rehab_config.schema import SHARED, build_config, dump_tree, merge_trees

ROOT = Path(__file__).resolve().parents[1]
MODES = ('model_based', 'state_feedback', 'output_feedback')
SCENARIOS = ('circle', 'mass_change', 'step')


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'reproduce_paper',
                        metavar='DIR', help='output directory (default results/reproduce_paper)')
    parser.add_argument('--engine', choices=('graph', 'offline'), default='offline',
                        help='offline (default): the closed loop in this process, about a '
                             'minute of CPU for the 18 runs (the paper\'s nine and the '
                             'baselines\' nine); graph: each run as the ROS 2 node graph in '
                             'lockstep, recorded, at about real time or slower: several '
                             'minutes for each nine 40 s runs')
    add_config_argument(parser)
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated seconds per run (default: the config's run.duration_s, "
                             '40 as the paper)')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help="error metrics over t >= S (default: the config's run.settle_s, "
                             'or a quarter of a shorter run)')
    parser.add_argument('--seed', type=int, default=None, metavar='N',
                        help="the first seed (default: the config's plant.seed)")
    parser.add_argument('--seeds', type=int, default=None, metavar='N',
                        help='offline engine: run the seeds --seed .. --seed+N-1 as one batch '
                             'per run and add the seed study to the report')
    parser.add_argument('--network', default=None, metavar='NAME',
                        help='RBF network profile of the runs (paper or learning); same as '
                             '--networks NAME')
    parser.add_argument('--networks', default=None, metavar='LIST',
                        help='comma-separated network profiles; the main report uses the '
                             "first, the seed study all (default: the config's run.network)")
    parser.add_argument('--domain-id', type=int, default=80, metavar='N',
                        help='graph engine: run i (from 0) uses ROS_DOMAIN_ID N + i '
                             '(default 80; the nine runs and the baselines\' nine: 80..97)')
    parser.add_argument('--composed', action='store_true',
                        help='graph engine: run the nodes in one process (faster)')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS),
                        help='comma-separated subset (default all three)')
    parser.add_argument('--modes', default=','.join(MODES),
                        help='comma-separated subset (default all three)')
    parser.add_argument('--baselines', default=None, metavar='LIST',
                        help='comma-separated laws to hold the NN laws against, claim by '
                             "claim (default: every law of the config's laws table besides "
                             "the paper's three: pid, computed_torque, slotine_li); '' for "
                             'none (the paper\'s nine runs only)')
    parser.add_argument('--table', action='store_true',
                        help='also print the results as a Markdown table (law, scenario, '
                             'errors, torque range, saturation, weights, stable)')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.out = args.out.resolve()     # the graph engine's bringup runs in the repository
    args.scenarios = [s for s in args.scenarios.split(',') if s]
    args.modes = [m for m in args.modes.split(',') if m]
    args.networks = ([args.network] if args.network is not None
                     else None if args.networks is None
                     else [n for n in args.networks.split(',') if n])
    if args.networks == []:
        parser.error('--networks: expected at least one profile')
    if args.seeds is not None and (args.seeds < 1 or args.engine != 'offline'):
        parser.error('--seeds: expected N >= 1, with --engine offline')
    bad = [m for m in args.modes if m not in MODES]
    if bad:
        parser.error(f'--modes: unknown {bad}; expected some of {list(MODES)}')
    if not 0 <= args.domain_id <= 101:
        parser.error('--domain-id: expected 0..101')
    return args


def resolve(args) -> dict:
    """config/, the --config files, then the flags typed: the tree every run starts from.
    Sets args.duration, settle, seed and networks to what the runs use (the report's
    header reads them)."""
    tree = config_tree(args)
    cfg = build_config(tree)
    if cfg.run.duration_s <= 1.0:
        raise ConfigError(f'run.duration_s (--duration): expected more than 1 s (the torque '
                          f'range starts at 1 s), got {cfg.run.duration_s}')
    args.duration, args.settle, args.seed = (cfg.run.duration_s, cfg.run.settle_s,
                                             cfg.plant.seed)
    args.gains = cfg.run.gains
    if args.networks is None:
        args.networks = [cfg.run.network]
    return tree


def run_tree(tree: dict, mode: str, scenario: str, network: str) -> dict:
    return merge_trees(tree, {SHARED: {'run': {'mode': mode, 'scenario': scenario,
                                               'network': network}}})


def run_config(tree: dict, mode: str, scenario: str, network: str):
    return build_config(run_tree(tree, mode, scenario, network))


# ------------------------------------------------------------------- engines
def run_offline(args, tree: dict, mode: str, scenario: str, run_dir: Path
                ) -> tuple[Trajectory, dict, dict]:
    from rehab_closed_loop.loop import ClosedLoop
    cfg = run_config(tree, mode, scenario, args.networks[0])
    traj, summary = ClosedLoop(cfg).run()
    save_run(run_dir, traj, summary)
    return traj, summary, {}


def save_run(run_dir: Path, traj: Trajectory, summary: dict) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    traj.save(run_dir / 'trajectory.npz')
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')


def run_seed_study(args, tree: dict, cfg, plan, out: Path) -> tuple[dict, list]:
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
            cfgs = seed_configs(run_config(tree, mode, scenario, network), seeds)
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


def run_graph(args, tree: dict, mode: str, scenario: str, run_dir: Path, bag: Path,
              domain_id: int) -> tuple[Trajectory, dict, dict]:
    from rehab_recording.bag import read_bag, summary_from_bag, trajectory_from_bag
    if run_dir.exists():
        shutil.rmtree(run_dir)
    if bag.exists():                 # our own output of an earlier run: replace it
        shutil.rmtree(bag)
    run_dir.mkdir(parents=True)
    bag.parent.mkdir(parents=True, exist_ok=True)
    # the run's whole tree as the one --config file: bringup applies nothing on top
    params = dump_tree(run_tree(tree, mode, scenario, args.networks[0]),
                       run_dir / 'run_config.yaml')
    cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--config', str(params),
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


def markdown_table(results: dict) -> str:
    """Every run of the main part as one Markdown table (--table)."""
    lines = ['| law | scenario | rms error [mrad] | max error [mrad] | torque range t>=1 s '
             '[N m] | saturated ticks | ‖Ŵ‖ final | stable |', '|---|---|---|---|---|---|---|---|']
    for (scenario, mode), r in results.items():
        s = r['summary']
        rms = ', '.join(f'{1e3 * v:.2f}' for v in s['rms_error_rad'])
        mx = ', '.join(f'{1e3 * v:.2f}' for v in s['max_abs_error_rad'])
        tau = ', '.join(f'{lo:.1f}..{hi:.1f}' for lo, hi in zip(
            s['torque_min_nm'], s['torque_max_nm'], strict=True))
        w = ', '.join(f'{v:.3f}' for v in s['weight_norm_final'])
        lines.append(f'| {mode} | {scenario} | {rms} | {mx} | {tau} | {s["saturated_ticks"]} '
                     f'| {w} | {s["stable"]} |')
    return '\n'.join(lines)


# ---------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        tree = resolve(args)
        cfg = build_config(tree)
    except ConfigError as err:
        print(f'error: invalid configuration: {err}', file=sys.stderr)
        return 2
    unknown = [s for s in args.scenarios if s not in cfg.scenarios]
    if unknown:
        print(f'error: unknown scenario {unknown[0]!r} (known: {sorted(cfg.scenarios)})',
              file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    baseline_modes = ([m for m in cfg.laws if m not in MODES] if args.baselines is None
                      else [m for m in args.baselines.split(',') if m])
    unknown = [m for m in baseline_modes if m not in cfg.laws or m in MODES]
    if unknown:
        others = sorted(m for m in cfg.laws if m not in MODES)
        print(f'error: --baselines: {unknown[0]!r} is not a baseline (the laws besides '
              f'the paper\'s three: {others})', file=sys.stderr)
        return 2
    plan = [(s, m) for s in args.scenarios for m in args.modes]
    baseline_plan = [(s, m) for s in args.scenarios for m in baseline_modes]
    results: dict[tuple[str, str], dict] = {}
    baselines: dict[tuple[str, str], dict] = {}
    started = time.perf_counter()
    runs = len(plan) * (len(args.networks) * args.seeds if args.seeds else 1) + len(
        baseline_plan)
    print(f'reproduce_paper: {runs} runs of {args.duration:g} s, engine {args.engine}, '
          f'networks {",".join(args.networks)}, output in {out}', flush=True)
    failures = 0
    sections: list = []
    if args.seeds is not None:
        results, sections = run_seed_study(args, tree, cfg, plan, out)
        plan = []
    # the baselines run once (the first seed), by the same engine as the paper's laws
    single = plan + baseline_plan
    if args.engine == 'graph' and args.domain_id + len(single) - 1 > 101:
        print(f'error: --domain-id: {len(single)} runs use the ids {args.domain_id}.. '
              f'{args.domain_id + len(single) - 1}, beyond 101', file=sys.stderr)
        return 2
    for i, (scenario, mode) in enumerate(single, 1):
        label = f'[{i}/{len(single)}] {mode} / {scenario}'
        print(f'{label} ...', end='', flush=True)
        t0 = time.perf_counter()
        name = f'{scenario}_{mode}'
        try:
            if args.engine == 'offline':
                traj, summary, extra = run_offline(args, tree, mode, scenario,
                                                   out / 'runs' / name)
            else:
                traj, summary, extra = run_graph(args, tree, mode, scenario,
                                                 out / 'runs' / name, out / 'bags' / name,
                                                 args.domain_id + i - 1)
        except (RuntimeError, OSError, ValueError) as err:
            failures += 1
            print(f' FAILED after {time.perf_counter() - t0:.1f} s: {err}', flush=True)
            continue
        into = results if mode in MODES else baselines
        into[(scenario, mode)] = {'traj': traj, 'summary': summary, **extra}
        note = '' if summary.get('stable') else ' (not stable)'
        if extra.get('bag_equals_live') is False:
            note += ' (bag summary differs from the live one)'
        print(f' done in {time.perf_counter() - t0:.1f} s{note}', flush=True)
    if not results:
        print('reproduce_paper: no run succeeded; no report', file=sys.stderr)
        return 1
    from rehab_analysis.report import write_paper_report
    report = write_paper_report(out, results, cfg, args, sections, baselines)
    (out / 'results.json').write_text(json.dumps([
        {'scenario': scenario, 'mode': mode, 'summary': r['summary'],
         **{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()
            if k not in ('traj', 'summary', 'seeds')}}
        for (scenario, mode), r in {**results, **baselines}.items()], indent=2,
        default=str) + '\n')
    if args.table:
        print(markdown_table({**results, **baselines}))
    print(f'reproduce_paper: {runs if args.seeds else len(results) + len(baselines)} runs in '
          f'{time.perf_counter() - started:.0f} s; '
          f'report {report}')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
