#!/usr/bin/env python3
"""Bounded soak: a long wall-clock run, then drift, memory and losses per node.

    .venv/bin/python bench/soak.py --minutes 10

Reports RSS at start and end of every node, the plant's drift against the wall
clock, every counted loss (samples skipped, ticks without a fresh command, rejected
messages) and the run summary.  It is a benchmark, not a test: it is not in CI.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from rehab_bringup.nodes import name_of_module

ROOT = Path(__file__).resolve().parents[1]


def rss_of(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def node_pids(marker: str) -> dict[str, int]:
    """PIDs of the node processes whose command line mentions the run directory."""
    pids = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        args = [a.decode(errors='replace') for a in cmdline]
        if '-m' in args and any(marker in a for a in args):
            module = args[args.index('-m') + 1]
            pids[name_of_module(module) or module] = int(entry.name)
    return pids


def sample_rss_until_exit(proc: subprocess.Popen, marker: str, every_s: float
                          ) -> dict[str, list[int]]:
    samples: dict[str, list[int]] = {}
    while proc.poll() is None:
        for name, pid in node_pids(marker).items():
            rss = rss_of(pid)
            if rss is not None:
                samples.setdefault(name, []).append(rss)
        try:
            proc.wait(timeout=every_s)
        except subprocess.TimeoutExpired:
            pass
    return samples


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--mode', default='output_feedback')
    parser.add_argument('--composed', action='store_true')
    parser.add_argument('--domain-id', type=int, default=95)
    parser.add_argument('--rss-every-s', type=float, default=30.0)
    parser.add_argument('--json', type=Path)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    seconds = args.minutes * 60.0
    with tempfile.TemporaryDirectory(prefix='rehab_soak_') as tmp:
        run_dir = Path(tmp)
        cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--clock', 'wall',
               '--mode', args.mode, '--duration', str(seconds), '--domain-id',
               str(args.domain_id), '--run-dir', str(run_dir), '--summary-json',
               str(run_dir / 'summary.json'), *(['--composed'] if args.composed else [])]
        print(f'soak: {args.minutes:.1f} min wall clock, {args.mode} '
              f'({"composed" if args.composed else "separate processes"})', flush=True)
        proc = subprocess.Popen(cmd)
        rss_samples = sample_rss_until_exit(proc, str(run_dir), args.rss_every_s)
        code = proc.returncode
        summary = json.loads((run_dir / 'summary.json').read_text())
        nodes = {p.stem: json.loads(p.read_text()) for p in run_dir.glob('*.json')
                 if p.stem != 'summary'}
    plant = nodes['plant']
    report = {
        'exit_code': code, 'minutes': args.minutes,
        'drift_ms': plant['run_wall_s'] * 1e3 - plant['ticks_completed'],
        'rss_kb': {n: {'start': s.get('rss_kb_start'), 'end': s.get('rss_kb_end')}
                   for n, s in sorted(nodes.items())},
        # RSS sampled every --rss-every-s: growth over the second half of the run tells
        # a leak (keeps growing) from warm-up (DDS caches, first-touch pages).
        'rss_kb_growth_second_half': {n: v[-1] - v[len(v) // 2] for n, v in
                                      sorted(rss_samples.items()) if len(v) >= 2},
        'rss_kb_samples': rss_samples,
        'losses': {'samples_skipped': plant['samples_skipped'],
                   'ticks_without_command': summary['timing']['ticks_without_command'],
                   'messages_rejected': summary['timing']['messages_rejected'],
                   'deadline_misses': summary['timing']['deadline_misses'],
                   'command_watchdog_ticks': plant.get('command_watchdog_ticks')},
        'period_within_1ms_0.5': plant['period_within_1_5ms'],
        'timing': summary['timing'], 'stable': summary['stable'],
        'rms_error_rad': summary['rms_error_rad'],
    }
    printable = {k: v for k, v in report.items() if k != 'rss_kb_samples'}
    print(json.dumps(printable, indent=2))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + '\n')
    return code


if __name__ == '__main__':
    sys.exit(main())
