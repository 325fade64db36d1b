#!/usr/bin/env python3
"""Does the recorder keep every sample of the wall-clock graph, quiet and next to load?

On the wall clock the recorder runs below the graph's four real-time nodes (bringup's
RT_PRIORITY), which take most of the two cores; its loop may fall seconds behind.  This
runs ``bringup.py --clock wall --record`` ``--runs`` times for ``--seconds`` each, next
to each number of ``--hogs`` CPU hogs at the normal priority in turn, and reports per
run what the recorder counted (rehab_recording: sequence gaps of the taps and of DDS,
and the plant's own count at the end), how far its loop fell behind, its CPU, and the
graph's safety verdict.  Target: nothing dropped.

    python bench/recorder_loss.py --runs 3 --seconds 30 --hogs 0,2 [--record]

``--record`` writes docs/benchmarks/recorder.md.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _graph import graph_env, start_hogs
from rehab_analysis.bench_record import BenchmarkRecord

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable



def one_run(work: Path, domain_id: int, seconds: float) -> dict:
    result = subprocess.run(
        [PY, str(ROOT / 'scripts' / 'bringup.py'), '--clock', 'wall', '--duration',
         str(seconds), '--record', str(work / 'bag'), '--no-respawn', '--quiet',
         '--domain-id', str(domain_id), '--run-dir', str(work / 'run'), '--summary-json',
         str(work / 's.json')], env=graph_env(domain_id), capture_output=True, text=True,
        timeout=seconds + 180)
    try:
        recorder = json.loads((work / 'run' / 'recorder.json').read_text())
        summary = json.loads((work / 's.json').read_text())
    except (OSError, ValueError) as err:
        return {'exit': result.returncode, 'error': f'{type(err).__name__}: {err}',
                'dropped': None}
    return {'exit': result.returncode, 'dropped': recorder['dropped'],
            'sequence_gaps': sum(recorder['sequence_gaps'].values()),
            'messages': sum(recorder['messages'].values()),
            'lag_peak_ms': recorder['lag_peak_ms'], 'backlog_peak': recorder['backlog_peak'],
            'cpu_s': recorder['cpu_s'], 'verdict': summary['safety']['verdict'],
            'deadline_misses': summary['timing'].get('deadline_misses')}


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--hogs', default='0,2',
                        help='CPU hogs at the normal priority beside the graph: one set of '
                             'runs for each number of this comma-separated list')
    parser.add_argument('--domain-id', type=int, default=63)
    parser.add_argument('--record', action='store_true',
                        help='write docs/benchmarks/recorder.md')
    return parser


def runs_next_to(hogs: int, args) -> list[dict]:
    started = start_hogs(hogs)
    rows = []
    try:
        for i in range(args.runs):
            with tempfile.TemporaryDirectory() as tmp:
                r = one_run(Path(tmp), args.domain_id, args.seconds)
            rows.append(r)
            print(f'{hogs} hog(s), run {i + 1}: ' + ', '.join(f'{k} {v}' for k, v in r.items()),
                  flush=True)
            time.sleep(1.0)
    finally:
        for hog in started:
            hog.kill()
    return rows


def table(hogs: int, rows: list[dict], seconds: float) -> list[str]:
    lossless = sum(r['dropped'] == 0 for r in rows)
    lines = [f'## Next to {hogs} CPU hog(s)', '',
             f'{len(rows)} runs of {seconds:g} s. {lossless} of {len(rows)} runs lost nothing.',
             '', '| run | exit | verdict | dropped | sequence gaps | messages | lag peak [ms] '
             '| backlog peak | recorder CPU [s] | deadline misses |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for i, r in enumerate(rows, 1):
        lines.append(f"| {i} | {r['exit']} | {r.get('verdict', r.get('error'))} | "
                     f"{r['dropped']} | {r.get('sequence_gaps', '-')} | "
                     f"{r.get('messages', '-')} | {r.get('lag_peak_ms', '-')} | "
                     f"{r.get('backlog_peak', '-')} | {r.get('cpu_s', '-')} | "
                     f"{r.get('deadline_misses', '-')} |")
    return lines + ['']


def main() -> int:
    args = build_parser().parse_args()
    try:
        hog_counts = [int(h) for h in args.hogs.split(',')]
    except ValueError:
        raise SystemExit(f'--hogs: expected numbers separated by commas, '
                         f'got {args.hogs!r}') from None
    record = BenchmarkRecord('recorder', 'The recorder on the wall clock, quiet and next to load')
    results = {hogs: runs_next_to(hogs, args) for hogs in hog_counts}
    every = [r for rows in results.values() for r in rows]
    lossless = sum(r['dropped'] == 0 for r in every)
    print(f'{lossless} of {len(every)} runs lost nothing')
    if args.record:
        lines = [f'Runs of `bringup.py --clock wall --record` (the default wall-clock graph) '
                 f'next to CPU hogs at the normal priority. Target: nothing dropped. '
                 f'{lossless} of {len(every)} runs lost nothing.', '',
                 'Dropped: samples lost between the publishers and the bag (the larger of the '
                 "sequence gaps and the plant's own count against the bag's). Our nodes' "
                 "per-tick topics reach the recorder through their taps "
                 "(docs/reference/clocks.md, \"The recorder\"). Lag: how long the oldest "
                 "message of a batch waited to be taken (the recorder's loop behind the "
                 'graph).', '']
        for hogs, rows in results.items():
            lines += table(hogs, rows, args.seconds)
        print(f'wrote {record.write(chr(10).join(lines))}')
    return 0 if lossless == len(every) else 1


if __name__ == '__main__':
    sys.exit(main())
