#!/usr/bin/env python3
"""Latency margin of each gain profile and law: the largest stable sensor-to-torque delay.

For every (profile, law) the offline closed loop (circle, 10 s by default) is run with
an emulated latency run.latency_ms, and the run's `stable` flag (summary.py: finite,
max |error| after settling below run.stability_error_bound_rad, no torque saturation
after 1 s) decides.  Stability need not be monotonic in the latency, so the search
first runs a coarse grid (0, 0.25, 0.5, 1, 2, 3, ... up to the bracket) as one batch
and takes the first unstable point upwards, then refines between the last stable and
that first unstable point with 7 points per round (one batch each, rehab_closed_loop.batch)
down to the resolution.  The margin is the largest latency found stable; the first
unstable latency is reported beside it.

    .venv/bin/python scripts/latency_sweep.py --out results/latency \
        --json results/latency/margins.json --measured-p99-ms 1.2

Two worker processes (one per core, a Dask LocalCluster: rehab_sweep); each runs one
(profile, law) search.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rehab_bringup.cli import add_config_argument, config_tree
from rehab_closed_loop.batch import BatchLoop
from rehab_config.errors import ConfigError
from rehab_config.schema import MODES, SHARED, build_config, merge_trees

PROFILES = ('paper', 'deployment')
WORKERS = 2
SECTIONS = 7          # latencies per refinement round (one batch)
# this script's defaults, under the --config files and the flags: short runs, judged
# over their second half
DEFAULTS = {SHARED: {'run': {'duration_s': 10.0}}}
SETTLE_FRACTION = 0.5


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    add_config_argument(parser)
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='simulated seconds per run (default 10, or a --config '
                             "file's run.duration_s)")
    parser.add_argument('--scenario', default=None,
                        help="default: the config's run.scenario")
    parser.add_argument('--laws', nargs='+', choices=MODES, default=list(MODES))
    parser.add_argument('--profiles', nargs='+', default=list(PROFILES),
                        help='gain profiles (default: paper deployment)')
    parser.add_argument('--network', default=None,
                        help='RBF network profile of the NN laws: paper or learning '
                             "(default: the config's run.network)")
    parser.add_argument('--max-ms', type=float, default=12.0, metavar='X',
                        help='upper end of the latency bracket [ms] (default 12)')
    parser.add_argument('--resolution-ms', type=float, default=0.05, metavar='X',
                        help='bisect until the bracket is this narrow [ms] (default 0.05)')
    parser.add_argument('--measured-p99-ms', type=float, metavar='X',
                        help='measured wall-clock p99 latency, drawn as a line on the plot')
    parser.add_argument('--out', type=Path, metavar='DIR', help='write latency_margins.png here')
    parser.add_argument('--json', type=Path, metavar='PATH', help='write the results here')
    parser.add_argument('--workers', type=int, default=WORKERS, choices=(1, 2),
                        help='worker processes (default 2)')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    return parser.parse_args(argv)


def coarse_grid(max_ms: float) -> list[float]:
    grid = [0.0, 0.25, 0.5]
    grid += [float(x) for x in range(1, int(max_ms) + 1)]
    if grid[-1] < max_ms:
        grid.append(max_ms)
    return [x for x in grid if x <= max_ms]


def base_tree(args: argparse.Namespace) -> dict:
    """config/, this script's defaults, the --config files, then the flags typed."""
    return config_tree(args, script_defaults=DEFAULTS, settle_fraction=SETTLE_FRACTION)


def stable_at(tree: dict, profile: str, law: str, latencies_ms: list[float]) -> list[bool]:
    """The `stable` flag of one offline run per latency, all run as one batch."""
    base = build_config(merge_trees(tree, {SHARED: {'run': {
        'mode': law, 'gains': profile, 'latency_ms': 0.0}}}))
    cfgs = [replace(base, run=base.run.replace(latency_ms=float(x))) for x in latencies_ms]
    with np.errstate(over='ignore', invalid='ignore'):    # unstable runs may overflow
        _, summaries = BatchLoop(cfgs).run(keep_trajectories=False)
    return [bool(s['stable']) for s in summaries]


def search(job: tuple) -> dict:
    """Coarse scan, then k-section, for one (profile, law); each round is one batch.

    The coarse grid runs at once and the bracket is [last stable before the first
    unstable, first unstable], as a scan upwards would find it; each refinement round
    runs SECTIONS points inside the bracket at once and keeps the same rule.
    """
    tree, profile, law, max_ms, resolution_ms = job
    start = time.perf_counter()
    runs: list[tuple[float, bool]] = []

    def probe(latencies: list[float]) -> list[bool]:
        flags = stable_at(tree, profile, law, latencies)
        runs.extend((round(x, 6), f) for x, f in zip(latencies, flags, strict=True))
        return flags

    grid = coarse_grid(max_ms)
    flags = probe(grid)
    last_stable: float | None = None
    first_unstable: float | None = None
    for latency, stable in zip(grid, flags, strict=True):
        if not stable:
            first_unstable = latency
            break
        last_stable = latency
    if last_stable is not None and first_unstable is not None:
        lo, hi = last_stable, first_unstable
        while hi - lo > resolution_ms:
            points = [lo + (hi - lo) * (i + 1) / (SECTIONS + 1) for i in range(SECTIONS)]
            new_hi = hi
            for latency, stable in zip(points, probe(points), strict=True):
                if not stable:
                    new_hi = latency
                    break
                lo = latency
            hi = new_hi
        last_stable, first_unstable = lo, hi
    return {'profile': profile, 'law': law, 'network': tree[SHARED]['run']['network'],
            'margin_ms': last_stable,              # None: unstable even at 0 ms
            'first_unstable_ms': first_unstable,   # None: stable over the whole bracket
            'stable_at_bracket_end': first_unstable is None,
            'runs': runs, 'wall_s': time.perf_counter() - start}


def format_margin(result: dict, max_ms: float) -> str:
    if result['margin_ms'] is None:
        return 'unstable at 0'
    if result['first_unstable_ms'] is None:
        return f'>= {max_ms:g}'
    return f'{result["margin_ms"]:.3f}'


def print_table(results: list[dict], max_ms: float) -> None:
    print(f'  {"profile":<11} {"law":<16} {"margin ms":>13} {"first unstable ms":>18} '
          f'{"runs":>5}')
    for r in results:
        unstable = ('-' if r['first_unstable_ms'] is None
                    else f'{r["first_unstable_ms"]:.3f}')
        print(f'  {r["profile"]:<11} {r["law"]:<16} {format_margin(r, max_ms):>13} '
              f'{unstable:>18} {len(r["runs"]):>5}')


def plot(results: list[dict], laws: list[str], profiles: list[str], max_ms: float,
         measured_p99_ms: float | None, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    by_key = {(r['profile'], r['law']): r for r in results}
    width = 0.8 / len(profiles)
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for p_index, profile in enumerate(profiles):
        xs, heights, labels = [], [], []
        for l_index, law in enumerate(laws):
            r = by_key.get((profile, law))
            if r is None:
                continue
            xs.append(l_index + (p_index - (len(profiles) - 1) / 2) * width)
            heights.append(r['margin_ms'] or 0.0)
            label = format_margin(r, max_ms)
            if r['margin_ms'] == 0.0 and r['first_unstable_ms'] is not None:
                label = f'< {r["first_unstable_ms"]:.3f}'
            labels.append(label)
        bars = ax.bar(xs, heights, width=width * 0.95, label=f'{profile} gains')
        for bar, text in zip(bars, labels, strict=True):
            ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                        xytext=(0, 3), textcoords='offset points', ha='center', fontsize=8)
    if measured_p99_ms is not None:
        ax.axhline(measured_p99_ms, color='tab:red', linestyle='--',
                   label=f'measured wall-clock p99 latency ({measured_p99_ms:g} ms)')
    tallest = max([r['margin_ms'] or 0.0 for r in results] + [measured_p99_ms or 0.0, 0.1])
    ax.set_ylim(0.0, 1.35 * tallest)     # room for the labels and the legend
    ax.set_xticks(range(len(laws)))
    ax.set_xticklabels([law.replace('_', ' ') for law in laws])
    ax.set_ylabel('largest stable sensor-to-torque latency [ms]')
    ax.set_title(title)
    ax.legend(loc='upper left', fontsize=8)
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        tree = base_tree(args)
        cfg = build_config(tree)
    except ConfigError as err:
        print(f'error: invalid configuration: {err}', file=sys.stderr)
        return 2
    unknown = [p for p in args.profiles if p not in cfg.controller.gains]
    if unknown:
        print(f'error: unknown gain profile {unknown[0]!r}', file=sys.stderr)
        return 2
    run = cfg.run
    jobs = [(tree, profile, law, args.max_ms, args.resolution_ms)
            for profile in args.profiles for law in args.laws]
    print(f'latency sweep: {run.scenario}, {run.duration_s:g} s per run, network '
          f'{run.network}, bracket 0..{args.max_ms:g} ms, resolution {args.resolution_ms:g} ms, '
          f'{args.workers} workers, {len(jobs)} searches')
    start = time.perf_counter()
    results: list[dict] = []
    if args.workers == 1:
        results = [search(job) for job in jobs]
    else:
        from distributed import as_completed

        from rehab_sweep.execute import DaskCluster
        cluster = DaskCluster(workers=args.workers)
        try:
            futures = [cluster.client.submit(search, job, pure=False) for job in jobs]
            for future in as_completed(futures):
                r = future.result()
                results.append(r)
                print(f'  done: {r["profile"]}/{r["law"]} ({len(r["runs"])} runs, '
                      f'{r["wall_s"]:.1f} s)', flush=True)
        finally:
            cluster.close()
    order = {(p, law): i for i, (_, p, law, *_) in enumerate(jobs)}
    results.sort(key=lambda r: order[(r['profile'], r['law'])])
    print()
    print_table(results, args.max_ms)
    print(f'total {time.perf_counter() - start:.1f} s wall')
    if args.measured_p99_ms is not None:
        for r in results:
            margin = r['margin_ms'] or 0.0
            verdict = 'covers' if margin > args.measured_p99_ms else 'does NOT cover'
            print(f'  {r["profile"]}/{r["law"]}: margin {verdict} the measured p99 '
                  f'{args.measured_p99_ms:g} ms')
    if args.out is not None:
        png = args.out / 'latency_margins.png'
        plot(results, args.laws, args.profiles, args.max_ms, args.measured_p99_ms, png,
             f'Latency margin ({run.scenario}, {run.duration_s:g} s offline runs)')
        print(f'wrote {png}')
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            'scenario': run.scenario, 'duration_s': run.duration_s, 'network': run.network,
            'bracket_ms': [0.0, args.max_ms], 'resolution_ms': args.resolution_ms,
            'coarse_grid_ms': coarse_grid(args.max_ms),
            'measured_p99_ms': args.measured_p99_ms, 'cpu_count': os.cpu_count(),
            'results': results}, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
