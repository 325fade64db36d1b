#!/usr/bin/env python3
"""Stalls of wall-clock runs: next to a CPU hog, beside a second graph, while
participants join, and the real-time settings against ``--realtime off``.

    .venv/bin/python bench/rt_stall.py                   # every part, this checkout
    .venv/bin/python bench/rt_stall.py --parts join --code /path/to/other/checkout

Parts (``--parts``, comma list):

* ``hog``: ``--runs`` default ``--clock wall`` runs of ``--seconds`` next to one CPU
  hog (``python3 -c 'while 1: pass'``): how many are clean (exit 0, verdict ok).
* ``pair``: next to the hog, a second graph started 2 s after the first: both
  should finish, slower, without a stop.
* ``rt``: default and ``--realtime off`` runs interleaved next to the hog, same
  benchmark: latency, periods, trips.
* ``join``: a ``--join-seconds`` run without, then one with, joins: up to ten times
  an rclpy node that subscribes to /joint_states (as ``ros2 topic echo`` does)
  starts, spins 1 s and exits; the longest gap between commands the plant saw (the
  age of the command it applied), and the trips.

``--code DIR`` runs another checkout's bringup and packages (its ``src/`` first on
PYTHONPATH) with this venv, for a before/after pair in one benchmark.  Every figure
goes to docs/benchmarks/rt_stall.md with --write-docs (BenchmarkRecord).  It is not
in CI.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rehab_analysis.bench_record import BenchmarkRecord
from rehab_analysis.graph_log import load_tick_log

ROOT = Path(__file__).resolve().parents[1]
HOG = [sys.executable, '-c', 'while 1: pass']
LISTENER = '''
import sys, rclpy
from sensor_msgs.msg import JointState
from rclpy.qos import qos_profile_sensor_data
rclpy.init()
node = rclpy.create_node('echo_%d' % int(sys.argv[1]))
node.create_subscription(JointState, '/joint_states', lambda m: None, qos_profile_sensor_data)
end = node.get_clock().now().nanoseconds + 1_000_000_000
while node.get_clock().now().nanoseconds < end:
    rclpy.spin_once(node, timeout_sec=0.05)
node.destroy_node()
rclpy.shutdown()
'''


def env_for(code: Path, domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    if code != ROOT:
        env['PYTHONPATH'] = os.pathsep.join([str(code / 'src'), env.get('PYTHONPATH', '')])
    return env


def start_graph(code: Path, domain: int, seconds: float, run_dir: Path,
                extra: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, str(code / 'scripts' / 'bringup.py'), '--clock', 'wall',
           '--duration', str(seconds), '--domain-id', str(domain), '--quiet',
           '--run-dir', str(run_dir), '--summary-json', str(run_dir / 'summary.json'), *extra]
    run_dir.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(cmd, env=env_for(code, domain), stdout=open(run_dir / 'out', 'w'),
                            stderr=subprocess.STDOUT)


def result(proc: subprocess.Popen, run_dir: Path, timeout_s: float) -> dict:
    try:
        rc = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    out = {'rc': rc}
    try:
        summary = json.loads((run_dir / 'summary.json').read_text())
        plant = json.loads((run_dir / 'plant.json').read_text())
        log = load_tick_log(run_dir, 'plant')
    except (OSError, ValueError) as err:
        out['error'] = f'{type(err).__name__}: {err}'
        return out
    safety = summary.get('safety', {})
    ages = log['command_age_ticks']
    started = np.flatnonzero(np.isfinite(ages))
    out.update({
        'verdict': safety.get('verdict'),
        'trips': safety.get('watchdog_trips', {}),
        'period_max_ms': plant['period_ms']['max'],
        'period_within_1_5ms': plant['period_within_1_5ms'],
        'latency_p99_ms': plant['latency_ms']['p99'], 'latency_max_ms': plant['latency_ms']['max'],
        # the longest gap between commands: the largest age of the command the plant
        # applied, after the first (the start-up hold is not a gap)
        'longest_gap_ms': float(np.nanmax(ages[started[0]:])) if started.size else None,
        'startup_hold_ticks': plant.get('startup_hold_ticks'),
    })
    return out


def clean(r: dict) -> bool:
    return r.get('rc') == 0 and r.get('verdict') == 'ok'


def row(label: str, r: dict) -> str:
    def f(key, fmt='{:.2f}'):
        v = r.get(key)
        return '–' if v is None else fmt.format(v)
    return (f'| {label} | {r.get("rc")} | {r.get("verdict", r.get("error", "–"))} | '
            f'{json.dumps(r.get("trips", {}))} | {f("period_max_ms", "{:.1f}")} | '
            f'{f("period_within_1_5ms", "{:.4f}")} | {f("latency_p99_ms")} | '
            f'{f("latency_max_ms", "{:.1f}")} | {f("longest_gap_ms", "{:.0f}")} |')


HEAD = ('| run | exit | verdict | watchdog trips | plant period max [ms] | periods within '
        '1 ± 0.5 ms | latency p99 [ms] | latency max [ms] | longest command gap [ms] |\n'
        '|---|---|---|---|---|---|---|---|---|')


class Bench:
    def __init__(self, args):
        self.args = args
        self.tmp = Path(tempfile.mkdtemp(prefix='rehab_rt_stall_'))
        self.domain = args.domain_id
        self.n = 0

    def run(self, extra: list[str] = (), seconds: float | None = None) -> tuple:
        self.n += 1
        run_dir = self.tmp / f'run{self.n}'
        seconds = self.args.seconds if seconds is None else seconds
        return start_graph(self.args.code, self.domain + self.n % 2, seconds, run_dir,
                           list(extra)), run_dir, seconds

    def wait(self, started) -> dict:
        proc, run_dir, seconds = started
        return result(proc, run_dir, seconds + 120)

    def part_hog(self) -> str:
        rows = []
        for i in range(self.args.runs):
            r = self.wait(self.run())
            rows.append(row(f'{i + 1}', r))
            print('hog', i + 1, r, flush=True)
        n_clean = sum('| 0 | ok |' in x for x in rows)
        return (f'## Next to one CPU hog: {n_clean} of {len(rows)} runs of '
                f'{self.args.seconds:g} s clean\n\n{HEAD}\n' + '\n'.join(rows))

    def part_pair(self) -> str:
        rows = []
        for i in range(self.args.pairs):
            first = self.run()
            time.sleep(2.0)
            second = self.run()
            for label, started in (('first', first), ('second', second)):
                r = self.wait(started)
                rows.append(row(f'pair {i + 1}, {label}', r))
                print('pair', i + 1, label, r, flush=True)
        n_clean = sum('| 0 | ok |' in x for x in rows)
        return (f'## Two graphs at once, next to one CPU hog (the second started 2 s '
                f'after the first): {n_clean} of {len(rows)} clean\n\n{HEAD}\n'
                + '\n'.join(rows))

    def part_rt(self) -> str:
        rows, res = [], {'default': [], 'off': []}
        for i in range(self.args.rt_runs):
            for label, extra in (('default', []), ('off', ['--realtime', 'off'])):
                r = self.wait(self.run(extra))
                res[label].append(r)
                rows.append(row(f'{label} {i + 1}', r))
                print('rt', label, i + 1, r, flush=True)
        lines = []
        for label, rs in res.items():
            ok = [r for r in rs if 'latency_p99_ms' in r]
            if ok:
                lines.append(f'* {label}: {sum(map(clean, rs))} of {len(rs)} clean; median '
                             f'latency p99 {np.median([r["latency_p99_ms"] for r in ok]):.2f} '
                             f'ms; median periods within 1 ± 0.5 ms '
                             f'{np.median([r["period_within_1_5ms"] for r in ok]):.4f}')
        return ('## Real-time settings (default with --clock wall) against --realtime off, '
                'interleaved, next to one CPU hog\n\n' + '\n'.join(lines) + f'\n\n{HEAD}\n'
                + '\n'.join(rows))

    def part_join(self) -> str:
        """A baseline run, then the same run with up to ten joins (as many as fit)."""
        seconds = self.args.join_seconds
        base = self.wait(self.run(seconds=seconds))
        print('join baseline', base, flush=True)
        started = self.run(seconds=seconds)
        proc, run_dir, _ = started
        env = env_for(self.args.code, self.domain + self.n % 2)
        while proc.poll() is None and not (run_dir / 'plant.log').exists():
            time.sleep(0.2)
        time.sleep(4.0)                                # start-up and ~2 s of run
        joins = []
        while len(joins) < 10 and proc.poll() is None:
            t0 = time.monotonic()
            subprocess.run([sys.executable, '-c', LISTENER, str(len(joins))], env=env,
                           timeout=120, capture_output=True)
            joins.append(time.monotonic() - t0)
        r = self.wait(started)
        print('join', len(joins), r, flush=True)
        return (f'## Joins of an rclpy /joint_states listener (as `ros2 topic echo`) during '
                f'a {seconds:g} s run: {len(joins)} joins (each process '
                f'{min(joins):.1f}–{max(joins):.1f} s from start to exit), against the same '
                f'run without joins\n\nLongest gap between commands: '
                f'**{r.get("longest_gap_ms")} ms** with joins, '
                f'{base.get("longest_gap_ms")} ms without.\n\n'
                f'{HEAD}\n{row("no joins", base)}\n{row("with joins", r)}')


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--parts', default='hog,pair,rt,join')
    parser.add_argument('--code', type=Path, default=ROOT,
                        help='the checkout to run (default: this one)')
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--pairs', type=int, default=3)
    parser.add_argument('--rt-runs', type=int, default=3)
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--join-seconds', type=float, default=40.0)
    parser.add_argument('--domain-id', type=int, default=90)
    parser.add_argument('--name', default='rt_stall')
    BenchmarkRecord.add_argument(parser, 'rt_stall')
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.code = args.code.resolve()
    parts = args.parts.split(',')
    record = BenchmarkRecord(args.name, 'Wall-clock stalls: CPU hog, two graphs, joins, '
                                        'real-time settings')
    bench = Bench(args)
    hog = subprocess.Popen(HOG) if set(parts) & {'hog', 'pair', 'rt'} else None
    sections = []
    try:
        for part in parts:
            sections.append(getattr(bench, f'part_{part}')())
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    # the command as typed, no path of this machine (the scratch logs are printed above)
    code = '' if args.code.resolve() == ROOT else ' --code CHECKOUT'
    body = (f'`bench/rt_stall.py --parts {args.parts}{code}`.\n\n' + '\n\n'.join(sections))
    print(body)
    print(f'scratch logs in {bench.tmp}')
    record.publish(body, args.write_docs)
    return 0


if __name__ == '__main__':
    sys.exit(main())
