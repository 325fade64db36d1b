#!/usr/bin/env python3
"""A/B of the graph's switches (issue 17 item 6), interleaved in one run.

    .venv/bin/python bench/switches_ab.py --repeats 3 --thread-tree /tmp/sw_thread

Each repeat runs every variant once, in turn, so a drift of the machine's load hits
all of them alike:

* lockstep, output feedback: separate processes with ``--fast-path`` on and off; the
  control process with ``--chain`` on and off; ``--composed``;
* lockstep recorded (``--record``): separate, composed with the recorder taking in the
  executor (``runtime.take_in_executor``, what bringup sets there) and, from the
  checkout ``--thread-tree`` whose recording.py sets it false, in its own thread;
* wall clock (real-time settings on), output feedback, per layout: p99 latency, misses;
* ``--plant external`` against examples/minimal_driver.py, per layout: samples answered.

Figures are medians over the repeats with min-max; written to
docs/benchmarks/switches.md.  The script measures switches that the same commit
deletes afterwards, so it runs on the commit its record names.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import benchmark_graph as bg
from rehab_analysis.bench_record import BenchmarkRecord

LOCKSTEP = {'separate, fast path on': [],
            'separate, fast path off': ['--fast-path', 'off'],
            'control process, chain on': ['--control-process'],
            'control process, chain off': ['--control-process', '--chain', 'off'],
            'composed': ['--composed']}
RECORDED = {'separate, recorded': [], 'composed, recorded, take in executor': ['--composed'],
            'composed, recorded, take in thread': ['--composed']}
LAYOUTS = {'separate': 'separate', 'control process': 'control', 'composed': 'composed'}


def lockstep(flags: list[str], seconds: float, domain_id: int, run_dir: Path,
             record: bool = False) -> dict:
    extra = ['--mode', 'output_feedback', '--duration', str(seconds), '--settle', '2', *flags]
    if record:
        extra += ['--record', str(run_dir.parent / f'{run_dir.name}_bag')]
    run = bg.run_bringup(extra, domain_id, run_dir)
    ticks = bg.ticks_of(run)
    window = run['cpu_window_s'] or run['summary']['wall_time_s']
    in_window = ticks * min(1.0, window / max(run['summary']['wall_time_s'], 1e-9))
    return {'rtf': run['summary']['real_time_factor'],
            'cpu_ms': sum(run['cpu_s'].values()) * 1e3 / max(in_window, 1)}


def in_tree(tree: Path | None, fn, *args, **kw):
    """Run ``fn`` with bringup and its nodes taken from the checkout ``tree``."""
    if tree is None:
        return fn(*args, **kw)
    root, path = bg.ROOT, os.environ.get('PYTHONPATH')
    bg.ROOT, os.environ['PYTHONPATH'] = tree, str(tree / 'src')
    try:
        return fn(*args, **kw)
    finally:
        bg.ROOT = root
        if path is None:
            os.environ.pop('PYTHONPATH')
        else:
            os.environ['PYTHONPATH'] = path


def spread(values: list[float], spec: str) -> str:
    return (f'{format(statistics.median(values), spec)} '
            f'({format(min(values), spec)}-{format(max(values), spec)})')


def table(title: str, columns: list[str], rows: dict[str, list[dict]],
          fields: list[tuple[str, str]]) -> str:
    lines = [f'## {title}', '', '| variant | ' + ' | '.join(columns) + ' |',
             '|---|' + '---|' * len(columns)]
    for name, runs in rows.items():
        cells = [spread([r[key] for r in runs], spec) for key, spec in fields]
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--lockstep-s', type=float, default=10.0)
    parser.add_argument('--wall-s', type=float, default=10.0)
    parser.add_argument('--external-s', type=float, default=10.0)
    parser.add_argument('--thread-tree', type=Path, required=True,
                        help='a checkout whose recording.py sets take_in_executor false')
    parser.add_argument('--domain-id', type=int, default=60)
    args = parser.parse_args(argv)
    record = BenchmarkRecord('switches', 'Switches A/B: fast path, chain, take in executor, '
                                         'process layouts')
    loads = []
    res: dict[str, dict[str, list[dict]]] = {'lock': {k: [] for k in LOCKSTEP},
                                             'rec': {k: [] for k in RECORDED},
                                             'wall': {k: [] for k in LAYOUTS},
                                             'ext': {k: [] for k in LAYOUTS}}
    d = args.domain_id
    with tempfile.TemporaryDirectory(prefix='rehab_switches_') as tmp:
        tmp = Path(tmp)
        for rep in range(args.repeats):
            loads.append(' / '.join(f'{x:.2f}' for x in os.getloadavg()))
            print(f'repeat {rep + 1}: load {loads[-1]}', flush=True)
            for i, (name, flags) in enumerate(LOCKSTEP.items()):
                res['lock'][name].append(lockstep(flags, args.lockstep_s, d,
                                                  tmp / f'lock{rep}_{i}'))
                print(f'  lockstep {name}: {res["lock"][name][-1]}', flush=True)
            for i, (name, flags) in enumerate(RECORDED.items()):
                tree = args.thread_tree if name.endswith('thread') else None
                res['rec'][name].append(in_tree(tree, lockstep, flags, args.lockstep_s, d,
                                                tmp / f'rec{rep}_{i}', record=True))
                print(f'  recorded {name}: {res["rec"][name][-1]}', flush=True)
            for name, layout in LAYOUTS.items():
                w = bg.wall(args.wall_s, d, tmp / f'wall{rep}', 'on', layout)
                res['wall'][name].append({'p99': w['latency_ms']['p99'],
                                          'p50': w['latency_ms']['p50'],
                                          'misses': w['misses'], 'within': 100 * w['within']})
                print(f'  wall {name}: {res["wall"][name][-1]}', flush=True)
                e = bg.external(args.external_s, d + 1, tmp / f'ext{rep}', 'on', layout)
                res['ext'][name].append({'answered': 100 * e['answered']})
                print(f'  external {name}: {res["ext"][name][-1]}', flush=True)
    body = '\n\n'.join([
        f'`bench/switches_ab.py --repeats {args.repeats}`: every variant once per repeat, '
        f'in turn; medians over the repeats (min-max). Lockstep {args.lockstep_s:.0f} s, '
        f'wall clock {args.wall_s:.0f} s, external driver {args.external_s:.0f} s, output '
        f'feedback. Load average (1/5/15) at the start of each repeat: '
        + '; '.join(loads) + '.',
        table('Lockstep', ['RTF', 'CPU over node processes per tick [ms]'], res['lock'],
              [('rtf', '.2f'), ('cpu_ms', '.2f')]),
        table('Lockstep, recorded', ['RTF', 'CPU over node processes per tick [ms]'],
              res['rec'], [('rtf', '.2f'), ('cpu_ms', '.2f')]),
        table('Wall clock, real-time settings on',
              ['latency p50 [ms]', 'latency p99 [ms]', 'deadline misses',
               'periods within 1 +- 0.5 ms [%]'], res['wall'],
              [('p50', '.2f'), ('p99', '.2f'), ('misses', '.0f'), ('within', '.2f')]),
        table('External Python driver at 1 kHz', ['samples answered [%]'], res['ext'],
              [('answered', '.2f')])])
    print(body)
    print(f'written: {record.write(body)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
