#!/usr/bin/env python3
"""Is the network worth it? Every law, the baselines too, on the plants and scenarios.

Offline closed loops (rehab_closed_loop.loop.ClosedLoop with rehab_closed_loop.plants),
each law x plant x scenario over the seeds --seed .. --seed+N-1, summarised per run by
rehab_analysis.summary plus two numbers of the trajectory (peak |tau| and the rms of the
torque rate, how rough the command is), then by rehab_analysis.stats.seed_statistics
(mean +- 95 % interval).  Prints a Markdown page; --write-docs writes it to
docs/guides/baselines-results.md (linked from docs/guides/baselines.md):

    .venv/bin/python scripts/baselines.py --seeds 3 --workers 2 --write-docs
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from rehab_analysis.stats import cell_statistics  # noqa: E402
from rehab_analysis.summary import TORQUE_WINDOW_START_S  # noqa: E402
from rehab_closed_loop.loop import ClosedLoop  # noqa: E402
from rehab_closed_loop.plants import build_plant  # noqa: E402
from rehab_config.registry import law_label  # noqa: E402
from rehab_config.schema import load_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS_PAGE = ROOT / 'docs/guides/baselines-results.md'
TITLE = '# Baselines results: every law against the controllers a user would pick'
# (label, run.mode, run.network): the paper's three, the learning profile, the baselines
LAWS = tuple((law_label(mode), mode, 'paper')
             for mode in ('model_based', 'state_feedback', 'output_feedback')) + (
    (f"{law_label('output_feedback').split(' (')[0]}, learning profile (ours)",
     'output_feedback', 'learning'),) + tuple(
    (law_label(mode), mode, 'paper') for mode in ('pid', 'computed_torque', 'slotine_li'))
# name -> (label, plant kind, effect set)
PLANTS = {'ours': ('ours (closed form)', 'sim', None),
          'ideal': ('MuJoCo ideal', 'mujoco', 'ideal'),
          'realistic': ('MuJoCo realistic', 'mujoco', 'realistic')}
# scenario -> duration [s]: the circle past one period (12.6 s) after the 5 s settle, the
# mass change (at 20 s) with 10 s after it, the step long settled
DURATIONS_S = {'circle': 20.0, 'mass_change': 30.0, 'step': 10.0}
SETTLE_S = 5.0


def torque_rate_rms(traj, dt_s: float, settle_s: float) -> list[float]:
    """rms of (tau_k - tau_{k-1}) / dt over t >= settle_s, per joint [N m/s]."""
    rate = np.diff(traj.torque_nm, axis=0) / dt_s
    return np.sqrt(np.mean(rate[traj.t_s[1:] >= settle_s] ** 2, axis=0)).tolist()


def run_one(job: tuple) -> dict:
    """One offline run: (mode, network, scenario, plant name, seed, duration scale)."""
    mode, network, scenario, plant, seed, scale = job
    cfg = load_config(overrides={'/**': {'run': {
        'mode': mode, 'network': network, 'scenario': scenario,
        # a scaled-down run (a quick look) settles over a quarter of its length at most;
        # a full one over SETTLE_S, as the page's header says (the 10 s step included)
        'duration_s': DURATIONS_S[scenario] * scale,
        'settle_s': SETTLE_S if scale >= 1 else min(SETTLE_S, DURATIONS_S[scenario] * scale / 4)}},
        'plant': {'seed': seed}})
    _, kind, effects = PLANTS[plant]
    effect_set = None if effects is None else cfg.plant.mujoco.effect_sets[effects]
    traj, summary = ClosedLoop(cfg, plant=build_plant(cfg, kind, effect_set)).run()
    summary['peak_torque_nm'] = np.maximum(np.abs(summary['torque_min_nm']),
                                           np.abs(summary['torque_max_nm'])).tolist()
    summary['torque_rate_rms_nmps'] = torque_rate_rms(traj, cfg.dt_s, SETTLE_S)
    return summary




def cell(stats: dict, key: str, scale: float = 1.0, digits: int = 3) -> str:
    """mean ± 95 % half-width, per joint, of a key of the summaries."""
    mean, half = stats['mean'].get(key), stats['ci95'].get(key)
    if mean is None:
        return 'n/a'
    means = mean if isinstance(mean, list) else [mean]
    halves = half if isinstance(half, list) else [half]
    return ', '.join('n/a' if m is None else f'{m * scale:.{digits}g}' if h is None
                     else f'{m * scale:.{digits}g} ± {h * scale:.2g}'
                     for m, h in zip(means, halves, strict=True))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='baselines.py', description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=3, metavar='N')
    parser.add_argument('--seed', type=int, default=0, metavar='N', help='the first seed')
    parser.add_argument('--plants', nargs='+', choices=list(PLANTS),
                        default=['ours', 'realistic'],
                        help='MuJoCo ideal gives the closed form\'s numbers; left out by '
                             'default')
    parser.add_argument('--scale', type=float, default=1.0, metavar='X',
                        help='every duration times X (>= 1 keeps the mass change in)')
    parser.add_argument('--workers', type=int, default=1, metavar='N',
                        help='forked processes (the machine has 2 cores; default 1)')
    parser.add_argument('--write-docs', action='store_true',
                        help=f'write the page to {DOCS_PAGE.relative_to(ROOT)}')
    parser.add_argument('--out', type=Path, help='write the page here')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    seeds = list(range(args.seed, args.seed + args.seeds))
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    # the code that runs: read now, not after the runs (the tree may move meanwhile)
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip() or 'unknown'
    if subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'], cwd=ROOT,
                      capture_output=True, text=True).stdout.strip():
        commit += '+dirty'
    cells = [(law, plant, sc) for law in LAWS for plant in args.plants for sc in DURATIONS_S]
    jobs = [(law[1], law[2], sc, plant, seed, args.scale)
            for law, plant, sc in cells for seed in seeds]
    stats = cell_statistics(run_one, jobs, len(seeds), args.workers)
    wall_s, load_end = time.perf_counter() - start, os.getloadavg()[0]
    durations = ', '.join(f'{sc} {d * args.scale:g} s' for sc, d in DURATIONS_S.items())
    lines = [
        TITLE, '',
        '<!-- Generated by scripts/baselines.py; do not edit. -->',
        f'Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} runs per row; the seed draws the '
        'user-force noise d(t) and, on MuJoCo realistic, the torque noise), '
        f'{durations}, paper gains, offline; commit `{commit}`, on {platform.node()} '
        f'({os.cpu_count()} cores). Errors and torque rate are over t >= {SETTLE_S:g} s, '
        'peak |τ| over t >= '
        f'{TORQUE_WINDOW_START_S:g} s; mean ± half-width of the 95 % t-interval of the '
        f'mean, per joint. {len(jobs)} runs took {wall_s:.0f} s on {args.workers} '
        f'process(es), load average {load_start:.1f} at the start and {load_end:.1f} at '
        'the end. Stable: every signal finite and the error below '
        'run.stability_error_bound_rad (50 mrad) after the settle time.', '',
        '| law | plant | scenario | rms error [mrad] | max error [mrad] | peak torque [N m] '
        '| torque rate rms [N m/s] | saturated ticks | stable |',
        '|---|---|---|---|---|---|---|---|---|']
    for (law, plant, sc), st in zip(cells, stats, strict=True):
        stable = sum(bool(r['stable']) for r in st['runs'])
        lines.append(f'| {law[0]} | {PLANTS[plant][0]} | {sc} | '
                     f'{cell(st, "rms_error_rad", 1e3)} | '
                     f'{cell(st, "max_abs_error_rad", 1e3)} | '
                     f'{cell(st, "peak_torque_nm")} | {cell(st, "torque_rate_rms_nmps")} | '
                     f'{cell(st, "saturated_ticks")} | {stable} of {len(seeds)} |')
    page = '\n'.join(lines) + '\n'
    print(page)
    for out in [DOCS_PAGE] * args.write_docs + [args.out] * (args.out is not None):
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(page)
        print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
