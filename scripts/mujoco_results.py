#!/usr/bin/env python3
"""The claim judged where it can fail: every law on our plant, MuJoCo ideal, MuJoCo realistic.

Offline closed loops (rehab_closed_loop.loop.ClosedLoop with rehab_closed_loop.plants),
each law x plant x scenario over the seeds --seed .. --seed+N-1, summarised by
rehab_analysis.summary (one summary per run) and rehab_analysis.stats.seed_statistics
(mean +- 95 % interval).  Then, for each law that loses on the realistic arm (its rms
error on the circle more than LOSS_FACTOR times the ideal arm's, or a run not stable),
the realistic effects one at a time (circle), to say which effect costs what.  Prints a
Markdown page; ``--write-docs`` writes it to docs/guides/mujoco_results.md (linked from
docs/guides/mujoco.md), ``--out PATH`` elsewhere:

    .venv/bin/python scripts/mujoco_results.py --seeds 3 --workers 2 --write-docs
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from rehab_analysis.stats import cell_statistics  # noqa: E402
from rehab_bringup.cli import add_config_argument, config_tree  # noqa: E402
from rehab_closed_loop.loop import ClosedLoop  # noqa: E402
from rehab_closed_loop.plants import build_plant  # noqa: E402
from rehab_config.errors import ConfigError  # noqa: E402
from rehab_config.registry import law_label  # noqa: E402
from rehab_config.schema import SHARED, build_config, merge_trees  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS_PAGE = ROOT / 'docs' / 'guides' / 'mujoco_results.md'
# (label, run.mode, run.network)
LAWS = tuple((law_label(mode), mode, 'paper')
             for mode in ('model_based', 'state_feedback', 'output_feedback')) + (
    (f"{law_label('output_feedback').split(' (')[0]}, learning profile (ours)",
     'output_feedback', 'learning'),)
# (label, plant kind, effect set)
PLANTS = (('ours (closed form)', 'sim', None), ('MuJoCo ideal', 'mujoco', 'ideal'),
          ('MuJoCo realistic', 'mujoco', 'realistic'))
SCENARIOS = ('circle', 'mass_change')
LOSS_FACTOR = 2.0
TITLE = '# MuJoCo results: every law on three plants'
# the effects of the realistic set, one at a time: the keys that turn each on
EFFECTS = (('viscous damping', ('joint_damping_nms_per_rad',)),
           ('Coulomb friction', ('coulomb_friction_nm',)),
           ('armature', ('armature_kgm2',)),
           ('encoder 2^17', ('encoder_counts_per_rev',)),
           ('torque noise', ('torque_noise_std_nm',)),
           ('torque ripple', ('torque_ripple_nm', 'torque_ripple_cycles_per_rev')),
           ('payload 0.5 kg', ('payload_kg',)),
           ('link mass error', ('link_mass_error_percent',)))


def run_one(job: tuple) -> dict:
    """One offline run: (base tree, mode, network, scenario, plant kind, effects, seed)."""
    tree, mode, network, scenario, kind, effects, seed = job
    cfg = build_config(merge_trees(tree, {SHARED: {'run': {
        'mode': mode, 'network': network, 'scenario': scenario}}, 'plant': {'seed': seed}}))
    _, summary = ClosedLoop(cfg, plant=build_plant(cfg, kind, effects)).run()
    return summary


def one_effect(cfg, name_keys: tuple[str, ...]):
    """The ideal set with only these keys taken from the realistic set."""
    sets = cfg.plant.mujoco.effect_sets
    realistic = sets['realistic']
    return sets['ideal'].replace(**{k: getattr(realistic, k) for k in name_keys})




def loses(ideal: dict, realistic: dict) -> bool:
    """The law does markedly worse on the realistic arm than on the ideal one."""
    worst = max(realistic['mean']['rms_error_rad'])
    return (worst > LOSS_FACTOR * max(ideal['mean']['rms_error_rad'])
            or not all(r['stable'] for r in realistic['runs']))


def cell(stats: dict, key: str, scale: float = 1.0, digits: int = 3) -> str:
    mean, half = stats['mean'].get(key), stats['ci95'].get(key)
    if mean is None:
        return 'n/a'
    means = mean if isinstance(mean, list) else [mean]
    halves = half if isinstance(half, list) else [half]
    out = []
    for m, h in zip(means, halves, strict=True):
        if m is None:
            out.append('n/a')
        elif h is None:
            out.append(f'{m * scale:.{digits}g}')
        else:
            out.append(f'{m * scale:.{digits}g} ± {h * scale:.2g}')
    return ', '.join(out)


def torque_range(stats: dict) -> str:
    lo, hi = stats['mean']['torque_min_nm'], stats['mean']['torque_max_nm']
    return ', '.join(f'{a:.1f}..{b:.1f}' for a, b in zip(lo, hi, strict=True))


def base_tree(args: argparse.Namespace) -> dict:
    """config/, the --config files, then the flags typed (--seed, --duration)."""
    return config_tree(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='mujoco_results.py', description=__doc__.split('\n')[0])
    add_config_argument(parser)
    parser.add_argument('--seeds', type=int, default=3, metavar='N',
                        help='seeds per row (default 3, as the docs page)')
    parser.add_argument('--seed', type=int, default=None, metavar='N',
                        help="the first seed (default: the config's plant.seed)")
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated seconds per run (default: the config's run.duration_s)")
    parser.add_argument('--workers', type=int, default=1, metavar='N',
                        help='forked processes (the machine has 2 cores; default 1)')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--write-docs', action='store_true',
                       help='write the page to docs/guides/mujoco_results.md (tracked)')
    where.add_argument('--out', type=Path, metavar='PATH', help='write the page here')
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        tree = base_tree(args)
        cfg = build_config(tree)
    except ConfigError as err:
        parser.error(f'invalid configuration: {err}')
    seeds = list(range(cfg.plant.seed, cfg.plant.seed + args.seeds))
    duration_s = cfg.run.duration_s
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    # the code that runs: read now, not after the runs (the tree may move meanwhile)
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip() or 'unknown'
    if subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'], cwd=ROOT,
                      capture_output=True, text=True).stdout.strip():
        commit += '+dirty'

    n = len(seeds)
    main_cells = [(law, plant, sc) for law in LAWS for plant in PLANTS for sc in SCENARIOS]
    jobs = [(tree, law[1], law[2], sc, plant[1], None if plant[2] is None else
             cfg.plant.mujoco.effect_sets[plant[2]], seed)
            for law, plant, sc in main_cells for seed in seeds]
    main_stats = cell_statistics(run_one, jobs, n, args.workers)
    by_cell = dict(zip(main_cells, main_stats, strict=True))
    losing = [law for law in LAWS if loses(by_cell[(law, PLANTS[1], 'circle')],
                                           by_cell[(law, PLANTS[2], 'circle')])]
    effect_cells = [(law, effect) for law in losing for effect in EFFECTS]
    effect_jobs = [(tree, law[1], law[2], 'circle', 'mujoco', one_effect(cfg, effect[1]),
                    seed) for law, effect in effect_cells for seed in seeds]
    effect_stats = cell_statistics(run_one, effect_jobs, n, args.workers)
    jobs += effect_jobs
    wall_s, load_end = time.perf_counter() - start, os.getloadavg()[0]

    lines = [
        TITLE, '',
        '<!-- Generated by scripts/mujoco_results.py; do not edit. -->',
        f'Seeds {seeds[0]}..{seeds[-1]} ({n} runs per row; the seed draws the user-force '
        'noise d(t) and, on MuJoCo realistic, the torque noise), '
        f'{duration_s:g} s each, {cfg.run.gains} gains, offline; commit `{commit}`. Errors '
        f'are over t >= settle_s = {cfg.run.settle_s:g} s, mean ± half-width '
        'of the 95 % t-interval of the mean, '
        'per joint. Torque range: the means of min and max of τ over t >= 1 s. '
        f'{len(jobs)} runs took {wall_s:.0f} s on {args.workers} process(es), load '
        f'average {load_start:.1f} at the start and {load_end:.1f} at the end.',
        '',
        '| law | plant | scenario | rms error [mrad] | max error [mrad] | torque range [N m] '
        '| saturated ticks | stable |',
        '|---|---|---|---|---|---|---|---|']
    for (law, plant, sc), st in zip(main_cells, main_stats, strict=True):
        stable = sum(bool(r['stable']) for r in st['runs'])
        lines.append(f'| {law[0]} | {plant[0]} | {sc} | {cell(st, "rms_error_rad", 1e3)} | '
                     f'{cell(st, "max_abs_error_rad", 1e3)} | {torque_range(st)} | '
                     f'{cell(st, "saturated_ticks")} | {stable} of {n} |')
    held = [law[0] for law in LAWS if law not in losing]
    lines += ['', '### Which effect costs what (MuJoCo, circle, one realistic effect at a time)',
              '', f'A law loses on the realistic arm when its rms error on the circle is more '
              f'than {LOSS_FACTOR:g} times that on the ideal arm (larger joint), or a run is '
              f'not stable. Losing: {", ".join(law[0] for law in losing) or "none"}; '
              f'holding: {", ".join(held) or "none"}. For each losing law, each row turns '
              'on one effect of the `realistic` set, the others off: rms error [mrad], mean '
              '± 95 % interval over the same seeds.', '']
    for law in losing:
        ideal = cell(by_cell[(law, PLANTS[1], 'circle')], 'rms_error_rad', 1e3)
        lines += [f'**{law[0]}**', '', '| effect | rms error [mrad] |', '|---|---|',
                  f'| none (ideal) | {ideal} |']
        for (cell_law, effect), st in zip(effect_cells, effect_stats, strict=True):
            if cell_law == law:
                lines.append(f'| {effect[0]} | {cell(st, "rms_error_rad", 1e3)} |')
        lines += [f'| all (realistic) | '
                  f'{cell(by_cell[(law, PLANTS[2], "circle")], "rms_error_rad", 1e3)} |', '']
    print('\n'.join(lines))
    out = DOCS_PAGE if args.write_docs else args.out
    if out is None:
        print('mujoco_results: page printed only (--write-docs writes '
              'docs/guides/mujoco_results.md)')
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text('\n'.join(lines) + '\n')
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
