#!/usr/bin/env python3
"""Benchmark the node graph: lockstep real-time factor and wall-clock timing.

    .venv/bin/python scripts/benchmark_graph.py                 # 40 s lockstep + 60 s wall
    .venv/bin/python scripts/benchmark_graph.py --lockstep-s 10 --wall-s 10 --json out.json

Prints, for separate processes and for --composed (one process):
* lockstep: real-time factor of the output-feedback run (target >= 1.0, stretch 2.0);
* wall clock: share of periods within 1 +- 0.5 ms (target >= 99.9 %), sample-to-
  command latency p50/p99/max (target p99 <= 1 ms), deadline misses and drift.
Figures are measured, never asserted: they depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_bringup(extra: list[str], domain_id: int, run_dir: Path) -> tuple[dict, dict]:
    summary_path = run_dir / 'summary.json'
    cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--quiet',
           '--domain-id', str(domain_id), '--run-dir', str(run_dir),
           '--summary-json', str(summary_path), *extra]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0 or not summary_path.exists():
        raise SystemExit(f'bringup failed ({result.returncode}):\n{result.stderr[-2000:]}')
    plant = json.loads((run_dir / 'plant.json').read_text())
    return json.loads(summary_path.read_text()), plant


def fmt(value, unit='') -> str:
    return 'n/a' if value is None else f'{value:.3f}{unit}'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--lockstep-s', type=float, default=40.0)
    parser.add_argument('--wall-s', type=float, default=60.0)
    parser.add_argument('--mode', default='output_feedback')
    parser.add_argument('--skip-composed', action='store_true')
    parser.add_argument('--domain-id', type=int, default=90)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args(argv)
    layouts = [('separate processes', [])]
    if not args.skip_composed:
        layouts.append(('composed (1 process)', ['--composed']))
    results = {}
    with tempfile.TemporaryDirectory(prefix='rehab_bench_') as tmp:
        for i, (name, flags) in enumerate(layouts):
            print(f'[{name}] lockstep {args.lockstep_s:.0f} s ...', flush=True)
            lock, _ = run_bringup(['--mode', args.mode, '--duration', str(args.lockstep_s),
                                   '--settle', str(min(5.0, args.lockstep_s / 2)),
                                   *flags], args.domain_id + 2 * i, Path(tmp) / f'lock{i}')
            print(f'[{name}] wall clock {args.wall_s:.0f} s ...', flush=True)
            settle = str(min(5.0, args.wall_s / 2))
            wall, plant = run_bringup(['--mode', args.mode, '--clock', 'wall', '--duration',
                                       str(args.wall_s), '--settle', settle, *flags],
                                      args.domain_id + 2 * i + 1, Path(tmp) / f'wall{i}')
            drift_ms = plant['run_wall_s'] * 1e3 - plant['ticks_completed']
            results[name] = {
                'lockstep_real_time_factor': lock['real_time_factor'],
                'lockstep_ticks': lock['ticks'], 'lockstep_wall_s': lock['wall_time_s'],
                'wall_period_within_1ms_0.5': plant['period_within_1_5ms'],
                'wall_period_ms': wall['timing']['period_ms'],
                'wall_latency_ms': wall['timing']['latency_ms'],
                'wall_deadline_misses': wall['timing']['deadline_misses'],
                'wall_samples_skipped': plant['samples_skipped'],
                'wall_ticks_without_command': wall['timing']['ticks_without_command'],
                'wall_drift_ms': drift_ms, 'wall_stable': wall['stable'],
                'wall_rms_error_rad': wall['rms_error_rad'],
            }
    print()
    print(f'mode {args.mode}; lockstep {args.lockstep_s:.0f} s, wall {args.wall_s:.0f} s')
    for name, r in results.items():
        lat, per = r['wall_latency_ms'], r['wall_period_ms']
        print(f'== {name}')
        print(f'  lockstep RTF                 {r["lockstep_real_time_factor"]:.2f}x '
              f'({r["lockstep_ticks"]} ticks in {r["lockstep_wall_s"]:.1f} s; target >= 1.0)')
        print(f'  wall periods in 1+-0.5 ms    {100 * r["wall_period_within_1ms_0.5"]:.2f} % '
              f'(target >= 99.9 %); p50 {fmt(per["p50"])} p99 {fmt(per["p99"])} '
              f'max {fmt(per["max"])} ms')
        print(f'  wall latency sample->cmd     p50 {fmt(lat["p50"])} p99 {fmt(lat["p99"])} '
              f'max {fmt(lat["max"])} ms (target p99 <= 1 ms)')
        print(f'  wall deadline misses         {r["wall_deadline_misses"]} '
              f'(samples skipped {r["wall_samples_skipped"]}, ticks without a fresh command '
              f'{r["wall_ticks_without_command"]})')
        print(f'  wall drift                   {r["wall_drift_ms"]:.3f} ms over the run')
        print(f'  wall run stable              {r["wall_stable"]} (rms error '
              f'{r["wall_rms_error_rad"][0]:.4f}, {r["wall_rms_error_rad"][1]:.4f} rad)')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
