#!/usr/bin/env python3
"""Analyze a recorded run: the bag alone gives the trajectory, summary, figures and report.

    .venv/bin/python scripts/analyze.py recordings/rosbag2_2026_01_01-12_00_00 --out results/a

Reads a rosbag2 bag written by ``bringup.py --record`` (or the recorder node run by
hand), rebuilds the run's trajectory from /plant/ground_truth, /reference,
/effort_controller/commands, /controller/status and /interaction_wrench
(rehab_recording.bag), and computes the same summary as the live run.  Writes into
``--out`` (default ``<BAG>_analysis`` beside the bag): summary.json,
trajectory.npz, the figures (PNG; PDF and SVG with --format) and report.html
(self-contained: the run's configuration, gains, seed and commit, figures, metrics).
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import html
import sys
import time
from pathlib import Path

from rehab_analysis.figures import FIGURE_FORMATS, caption, write_figures
from rehab_analysis.summary import format_summary_table
from rehab_bringup.cli import write_summary_json
from rehab_recording.bag import BagError, read_bag, summary_from_bag, trajectory_from_bag


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path, help='rosbag2 directory (metadata.yaml + .mcap)')
    parser.add_argument('--out', type=Path, metavar='DIR',
                        help='output directory (default: <BAG>_analysis)')
    parser.add_argument('--summary-json', type=Path, metavar='PATH',
                        help='also write the summary here')
    parser.add_argument('--no-figures', action='store_true', help='summary only')
    parser.add_argument('--format', default='png', metavar='LIST',
                        help='figure formats, comma-separated, of png, pdf and svg (default '
                             'png; PNG is always written, for report.html)')
    parser.add_argument('--dpi', type=int, default=200, metavar='N',
                        help='resolution of the PNG figures (default 200)')
    parser.add_argument('--quiet', action='store_true',
                        help='no summary table (make demo: bringup has just printed it)')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.formats = tuple(f.strip().lower() for f in args.format.split(',') if f.strip())
    unknown = [f for f in args.formats if f not in FIGURE_FORMATS]
    if unknown or not args.formats:
        parser.error(f'--format: expected some of {",".join(FIGURE_FORMATS)}, '
                     f'got {args.format!r}')
    if args.dpi < 10:
        parser.error(f'--dpi: expected at least 10, got {args.dpi}')
    return args


def bag_section(run) -> str:
    from rehab_analysis.report import table_html
    rows = [(topic, run.topic_types.get(topic, ''), count)
            for topic, count in sorted(run.topic_counts.items())]
    meta = run.metadata
    info = (f'<p class="small">rosbag2 version {meta.get("version")}, storage '
            f'{html.escape(str(meta.get("storage_identifier")))}, '
            f'{meta.get("message_count")} messages, files '
            f'{html.escape(", ".join(meta.get("relative_file_paths", [])))}.</p>')
    return info + table_html(('topic', 'type', 'messages'), rows)


def identity(run) -> list[tuple[str, str]]:
    """The run's configuration, gains, seed and commit, from the parameters in the bag."""
    import yaml

    from rehab_analysis.bench_record import code_commit
    from rehab_analysis.report import run_rows
    from rehab_config.errors import ConfigError
    from rehab_config.schema import build_config
    try:
        raw = yaml.safe_load(run.params_yaml or '') or {}
        cfg = build_config({node: body['ros__parameters'] for node, body in raw.items()})
    except (yaml.YAMLError, ConfigError, KeyError, TypeError, AttributeError) as err:
        return [('configuration', f'not readable from the bag: {err}'),
                ('commit', f'{code_commit()} (of this analysis)')]
    return run_rows(cfg, 'the merged parameter file kept in the bag (params.yaml)',
                    f'{code_commit()} (of this analysis)')


def safety_timeline(traj, events: list[dict], path: Path, title: str) -> Path:
    """q, dq and tau over the run with every safety event as a vertical line."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    series = ((traj.position_rad, 'q [rad]'), (traj.velocity_radps, 'dq [rad/s]'),
              (traj.torque_nm, 'tau [N m]'))
    colors = {'estop': 'red', 'safe_stop': 'darkorange', 'plant_limit_stop': 'darkorange',
              'command_watchdog': 'grey', 'measurement_watchdog': 'grey',
              'second_publisher': 'purple'}
    for ax, (values, label) in zip(axes, series, strict=True):
        for j in range(2):
            ax.plot(traj.t_s, values[:, j], label=f'joint {j + 1}', linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for e in events:
        if e.get('t_s') is None:
            continue
        for ax in axes:
            ax.axvline(e['t_s'], color=colors.get(e['kind'], 'black'), linewidth=0.8,
                       linestyle='--')
        axes[0].annotate(e['kind'], (e['t_s'], 1.0), xycoords=('data', 'axes fraction'),
                         rotation=90, fontsize=7, va='top')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(f'Safety events: {title}', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    args = parse_args(argv)
    bag = args.bag
    out = args.out or bag.parent / f'{bag.name}_analysis'
    start = time.perf_counter()
    try:
        run = read_bag(bag)
        traj, info = trajectory_from_bag(run)
        summary = summary_from_bag(run, traj, info)
    except (BagError, FileNotFoundError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    s = run.settings
    print(f'bag {bag}: {s["mode"]} / {s["scenario"]} / gains {s["gains"]} / clock '
          f'{s["clock"]}, {info["ticks"]} ticks (read in {time.perf_counter() - start:.1f} s)')
    if not args.quiet:
        print(format_summary_table(summary))
    out.mkdir(parents=True, exist_ok=True)
    write_summary_json(summary, out / 'summary.json')
    write_summary_json(summary, args.summary_json)
    traj.save(out / 'trajectory.npz')
    if args.no_figures:
        print(f'wrote {out / "summary.json"}')
        return 0
    from rehab_analysis.report import write_run_report
    title = f'{s["mode"]}, {s["scenario"]}, {s["gains"]} gains ({s["clock"]} clock)'
    paths = write_figures({s['mode']: traj}, out, title, scenario=s['scenario'],
                          formats=args.formats, dpi=args.dpi)
    events = (summary.get('safety') or {}).get('events') or []
    if events:   # the plant's events (e-stop, its own stops, watchdog) on the timeline
        paths.append(safety_timeline(traj, events, out / 'safety_timeline.png', title))
    figures = [(p, caption(p.stem, s['scenario'], title.capitalize())) for p in paths]
    report = write_run_report(out / 'report.html', f'Recorded run: {title}', summary, figures,
                              [('Bag contents', bag_section(run))], run=identity(run))
    print(f'wrote {out / "summary.json"} and {out / "trajectory.npz"}')
    for path in paths:
        others = [path.with_suffix(f'.{f}') for f in args.formats if f != 'png']
        print(f'figure: {path}' + ''.join(f', {o.name}' for o in others if o.exists()))
    print(f'report: {report}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
