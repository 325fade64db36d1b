#!/usr/bin/env python3
"""A driver at normal priority next to a CPU hog: can it make the graph unsafe?

The contract asks a driver process to run at SCHED_FIFO 85, above the graph's nodes
(docs/guides/connect-robot.md, "Priorities").  A new user's driver may not: this runs
``examples/minimal_driver.py`` (written from the contract alone, no import of this
project) at the normal scheduler, in its own process, against
``bringup.py --plant external --clock wall`` (the graph's real-time priorities as
bringup sets them), next to one CPU hog, ``--runs`` times for ``--seconds`` each.

Per run it reports the graph side's safety verdict and events (a hold on a late sample
is no event: rehab_controller.reentry), the late samples held and handed over, and the
share of the driver's samples answered (from its first to its last answered one; a tick
the driver woke too late for is skipped, no sample, and counted).
Target: no safety event on the graph side in any run, and at least 99 % answered.

    python bench/starved_driver.py --runs 10 --seconds 12 [--record]
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _graph import graph_env, start_hogs
from rehab_analysis.bench_record import BenchmarkRecord

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable



def one_run(work: Path, domain_id: int, seconds: float, realtime: str) -> dict:
    env = graph_env(domain_id)
    driver = subprocess.Popen([PY, str(ROOT / 'examples' / 'minimal_driver.py'),
                               '--duration', str(seconds + 3), '--stats',
                               str(work / 'driver.json')], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        result = subprocess.run([PY, str(ROOT / 'scripts' / 'bringup.py'), '--plant',
                                 'external', '--clock', 'wall', '--duration', str(seconds),
                                 '--realtime', realtime,
                                 '--quiet', '--domain-id', str(domain_id), '--run-dir',
                                 str(work / 'run'), '--summary-json', str(work / 's.json')],
                                env=env, capture_output=True, text=True,
                                timeout=seconds + 180)
    finally:       # it ends by itself (its stats written) a few seconds after the run
        try:
            driver.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    if not (work / 's.json').exists():
        return {'exit': result.returncode, 'verdict': 'no summary',
                'events': [result.stderr.strip().splitlines()[-1:]], 'answered': 0.0}
    summary = json.loads((work / 's.json').read_text())
    stats = json.loads((work / 'driver.json').read_text()) \
        if (work / 'driver.json').exists() else {}
    window = stats.get('samples_in_answered_window', 0)
    safety = summary['safety']
    return {'exit': result.returncode, 'verdict': safety['verdict'],
            'events': [f"{e['side']} {e['kind']} {e['t_s']}" for e in safety['events']][:4],
            'late_samples': safety.get('late_samples'),
            'answered': stats.get('samples_answered', 0) / window if window else 0.0,
            # ticks the driver woke too late for and skipped (it published no sample)
            'skipped': stats.get('skipped_ticks'),
            'latency_p99_ms': summary['timing']['latency_ms'].get('p99'),
            'rms_error_rad': summary.get('rms_error_rad')}


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--seconds', type=float, default=12.0)
    parser.add_argument('--hogs', type=int, default=1)
    parser.add_argument('--domain-id', type=int, default=61)
    parser.add_argument('--graph-realtime', choices=('auto', 'on', 'off'), default='auto',
                        help="bringup's --realtime for the graph (auto: its default)")
    parser.add_argument('--record', action='store_true',
                        help='write docs/benchmarks/starved_driver.md')
    return parser


def main() -> int:
    args = build_parser().parse_args()
    record = BenchmarkRecord('starved_driver', 'A driver at normal priority next to a CPU hog')
    hogs = start_hogs(args.hogs)
    rows = []
    try:
        for i in range(args.runs):
            with tempfile.TemporaryDirectory() as tmp:
                r = one_run(Path(tmp), args.domain_id, args.seconds, args.graph_realtime)
            rows.append(r)
            print(f'run {i + 1}: exit {r["exit"]}, verdict {r["verdict"]}, answered '
                  f'{100 * r["answered"]:.2f} %, driver skipped {r.get("skipped")} ticks, '
                  f'late {r.get("late_samples")}, p99 '
                  f'{r.get("latency_p99_ms")} ms, events {r["events"]}', flush=True)
            time.sleep(1.0)
    finally:
        for hog in hogs:
            hog.kill()
    clean = sum(r['verdict'] in ('ok', 'estop only') and r['answered'] >= 0.99 for r in rows)
    print(f'{clean} of {len(rows)} runs clean (no graph-side safety event, >= 99 % answered)')
    if args.record:
        lines = [f'{args.runs} runs of {args.seconds:g} s, `examples/minimal_driver.py` at the '
                 f'normal scheduler against `bringup.py --plant external --clock wall`, next '
                 f'to {args.hogs} CPU hog(s); bringup `--realtime {args.graph_realtime}`. '
                 f'Target: no graph-side safety event, >= 99 % of the samples answered.', '',
                 'Answered: the share of the samples the driver published (from its first '
                 'to its last answered one) that a command answered; a tick the driver woke '
                 'too late for it skips (no sample), counted in the next column.', '',
                 '| run | exit | verdict | answered | driver skipped [ticks] | late held / '
                 'handed over | latency p99 [ms] | events |',
                 '|---|---|---|---|---|---|---|---|']
        for i, r in enumerate(rows, 1):
            late = r.get('late_samples') or {}
            lines.append(f'| {i} | {r["exit"]} | {r["verdict"]} | {100 * r["answered"]:.2f} % '
                         f'| {r.get("skipped")} | {late.get("held", "-")} / '
                         f'{late.get("handovers", "-")} | '
                         f'{r.get("latency_p99_ms")} | {"; ".join(r["events"]) or "none"} |')
        lines += ['', f'**{clean} of {len(rows)} runs clean.**']
        record.write('\n'.join(lines))
    return 0 if clean == len(rows) else 1


if __name__ == '__main__':
    raise SystemExit(main())
