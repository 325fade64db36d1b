#!/usr/bin/env python3
"""Soak: the default wall-clock graph, recorded, for ``--minutes``; memory, timing per
minute, every counted loss and the bag's size.

    .venv/bin/python bench/soak.py --minutes 60 --record      # the hour, into the docs
    .venv/bin/python bench/soak.py --minutes 2 --json out.json

It runs ``bringup.py --clock wall --record`` (the default gains and network of the
wall clock) with respawn off (a death ends the soak) and reports:

* each node's RSS when it was configured, when time started, after the first minute
  and at the end, and its growth per hour (from the first minute to the end: the
  first minute holds the warm-up, DDS caches and first-touch pages);
* for each minute, from the plant's per-tick log: the command latency p50 and p99 and
  the deadline misses (a wake-up more than half a tick late), the ticks without a
  fresh command, and whether they drift (the last minute against the first);
* every counted loss: data lost (messages the recorder dropped, rows a node's tick log
  could not place, chunk writes that failed) and timing losses (samples skipped, ticks
  without a command, deadline misses, messages rejected as late or malformed);
* the bag's size.

The verdict fails on memory growth (more than ``--max-growth-mb`` from the first
minute to the end), on the plant's or the controller's per-tick log holding more than
``--max-log-chunks`` chunks in memory at the end (a log the disk does not take), on
drift, on any data loss and on a stop; timing losses
(watchdog trips included: bringup's exit 3) are reported per minute and judged by the
drift.  ``--record`` writes docs/benchmarks/soak.md
(rehab_analysis.bench_record).  Exit code: bringup's when it failed, else 1 for a
failed verdict, else 0.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rehab_analysis.bench_record import BenchmarkRecord
from rehab_analysis.graph_log import load_node_log
from rehab_bringup.nodes import name_of_module

ROOT = Path(__file__).resolve().parents[1]
TICKS_PER_MINUTE = 60_000
MISS_MS = 0.5                 # a wake-up later than half a tick (rehab_robot.wall_schedule)
TICK_LOG_NODES = ('plant', 'controller')    # the nodes that log every tick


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


def time_started(run_dir: Path) -> bool:
    try:
        return 'time starts' in (run_dir / 'plant.log').read_text(errors='replace')
    except OSError:
        return False


def sample_rss_until_exit(proc: subprocess.Popen, run_dir: Path, every_s: float
                          ) -> dict[str, list[tuple[float, int]]]:
    """{node: [(seconds since time started, RSS [KiB])]}, sampled every ``every_s``
    once time runs (and once as it starts)."""
    samples: dict[str, list[tuple[float, int]]] = {}
    t0 = None
    interrupted = []

    def on_interrupt(_signum, _frame) -> None:
        # Ctrl-C reached bringup too (one process group): it stops the graph and writes
        # its summary, which we wait for and report, the part that ran.  A handler, not
        # `except KeyboardInterrupt` around the wait: the signal may come while we sample.
        if interrupted:
            raise KeyboardInterrupt
        interrupted.append(True)
        print('soak: interrupted; waiting for bringup to stop the graph and write its '
              'summary (Ctrl-C again to abandon the report)', flush=True)
    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        while proc.poll() is None:
            if t0 is None and time_started(run_dir):
                t0 = time.monotonic()
            if t0 is not None:
                now = time.monotonic() - t0
                for name, pid in node_pids(str(run_dir)).items():
                    rss = rss_of(pid)
                    if rss is not None:
                        samples.setdefault(name, []).append((now, rss))
            try:
                proc.wait(timeout=every_s if t0 is not None else 0.2)
            except subprocess.TimeoutExpired:
                pass
    finally:
        signal.signal(signal.SIGINT, previous)
    return samples


def memory(samples: list[tuple[float, int]], stats: dict) -> dict:
    """RSS [MB] at configure, start, after the first minute, at the end; growth."""
    mb = 1.0 / 1024.0
    out = {'configure_mb': stats.get('rss_kb_start', 0) * mb if stats else None,
           'start_mb': samples[0][1] * mb if samples else None,
           'minute_1_mb': None, 'end_mb': samples[-1][1] * mb if samples else None,
           'growth_mb': None, 'growth_mb_per_hour': None,
           # the tick log's chunks in memory (4 while its writer keeps up)
           'tick_log_chunks': (stats.get('tick_log') or {}).get('chunks_allocated'),
           'safety_events': len(stats.get('safety_events') or [])}
    after = [(t, r) for t, r in samples if t >= 60.0]
    if after and samples[-1][0] > after[0][0]:
        (t1, r1), (t2, r2) = after[0], samples[-1]
        out['minute_1_mb'] = r1 * mb
        out['growth_mb'] = (r2 - r1) * mb
        out['growth_mb_per_hour'] = (r2 - r1) * mb / (t2 - t1) * 3600.0
    return out


def per_minute(plant: dict, controller: dict, ticks: int) -> list[dict]:
    """Timing of each minute (the last may be partial) from the per-tick logs."""
    rows = []
    for m, start in enumerate(range(0, ticks, TICKS_PER_MINUTE)):
        end = min(start + TICKS_PER_MINUTE, ticks)
        latency = plant['command_latency_ms'][start:end]
        latency = latency[np.isfinite(latency)]
        late = plant['wake_late_ms'][start:end]
        rows.append({
            'minute': m + 1, 'ticks': int(end - start),
            'latency_p50_ms': float(np.percentile(latency, 50)) if len(latency) else None,
            'latency_p99_ms': float(np.percentile(latency, 99)) if len(latency) else None,
            'deadline_misses': int(np.count_nonzero(late > MISS_MS)),
            'ticks_without_command': int(end - start - np.count_nonzero(
                controller['computed'][start:end]))})
    return rows


def drift(minutes: list[dict], clock_drift_ms: float) -> list[str]:
    """What drifts: the last full minute against the first (p50 and p99 latency,
    deadline misses), and the plant's clock against the wall."""
    found = []
    full = [m for m in minutes if m['ticks'] == TICKS_PER_MINUTE and m['latency_p50_ms']]
    if len(full) >= 2:
        first, last = full[0], full[-1]
        if last['latency_p50_ms'] > 2.0 * first['latency_p50_ms'] + 0.5:
            found.append(f"latency p50 {first['latency_p50_ms']:.3f} -> "
                         f"{last['latency_p50_ms']:.3f} ms")
        if last['latency_p99_ms'] > 3.0 * first['latency_p99_ms'] + 2.0:
            found.append(f"latency p99 {first['latency_p99_ms']:.3f} -> "
                         f"{last['latency_p99_ms']:.3f} ms")
        if last['deadline_misses'] > 4 * first['deadline_misses'] + 200:
            found.append(f"deadline misses {first['deadline_misses']} -> "
                         f"{last['deadline_misses']} a minute")
    if abs(clock_drift_ms) > 100.0:
        found.append(f'the 1 kHz schedule drifted {clock_drift_ms:.1f} ms from the wall')
    return found


def losses(summary: dict, nodes: dict[str, dict]) -> tuple[dict, dict]:
    """(data losses, timing losses), every one counted by some node or the recorder."""
    recording = summary.get('recording') or {}
    data = {'recorder_dropped': recording.get('dropped')}
    for name, stats in sorted(nodes.items()):
        log = stats.get('tick_log')
        if log:
            data[f'{name}.tick_log_late_rows'] = log['late_rows']
            data[f'{name}.tick_log_write_errors'] = len(log['write_errors'])
    plant = nodes['plant']
    # a rejected message is the validators' answer to what came late or wrong (a sample
    # older than the stamp window on a starved host): counted, per node and topic
    timing = {'messages_rejected': summary['timing']['messages_rejected'],
              'rejected': summary['safety']['rejected'],
              'samples_skipped': plant['samples_skipped'],
              'ticks_without_command': summary['timing']['ticks_without_command'],
              'deadline_misses': summary['timing']['deadline_misses'],
              'command_watchdog_ticks': plant.get('command_watchdog_ticks'),
              'late_commands': plant.get('late_commands')}
    return data, timing


def run_soak(args) -> dict:
    if args.keep is not None:
        if args.keep.exists():
            raise SystemExit(f'soak: {args.keep} exists already')
        return _run_soak(args, args.keep)
    with tempfile.TemporaryDirectory(prefix='rehab_soak_') as tmp:
        return _run_soak(args, Path(tmp))


def _run_soak(args, where: Path) -> dict:
    seconds = args.minutes * 60.0
    run_dir, bag = where / 'run', where / 'bag'
    cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--clock', 'wall',
           '--mode', args.mode, '--duration', str(seconds), '--domain-id',
           str(args.domain_id), '--run-dir', str(run_dir), '--summary-json',
           str(run_dir / 'summary.json'), '--record', str(bag), '--no-respawn',
           '--quiet']
    print(f'soak: {args.minutes:g} min wall clock, {args.mode}, recorded', flush=True)
    proc = subprocess.Popen(cmd)
    rss = sample_rss_until_exit(proc, run_dir, args.rss_every_s)
    code = proc.returncode
    summary = json.loads((run_dir / 'summary.json').read_text())
    nodes = {p.stem: json.loads(p.read_text()) for p in run_dir.glob('*.json')
             if p.stem != 'summary'}
    plant_log, ctrl_log = load_node_log(run_dir, 'plant'), load_node_log(run_dir,
                                                                        'controller')
    ticks = int(nodes['plant']['ticks_completed'])
    minutes = per_minute(plant_log[0], ctrl_log[0], ticks)
    plant = nodes['plant']
    if ticks < int(round(seconds * 1000)):
        print(f'soak: the run ended after {ticks / 60000:.2f} of {args.minutes:g} min '
              f'(exit {code}); the report covers that part', flush=True)
    clock_drift_ms = plant['run_wall_s'] * 1e3 - ticks * 1.0
    data_losses, timing_losses = losses(summary, nodes)
    report = {
        'exit_code': code, 'minutes': round(ticks / 60000, 3), 'ticks': ticks,
        'memory': {n: memory(rss.get(n, []), nodes.get(n, {})) for n in sorted(nodes)},
        'per_minute': minutes, 'clock_drift_ms': clock_drift_ms,
        'drift': drift(minutes, clock_drift_ms),
        'data_losses': data_losses, 'timing_losses': timing_losses,
        'bag_bytes': (summary.get('recording') or {}).get('bytes'),
        'latency_ms': summary['timing']['latency_ms'],
        'rms_error_rad': summary['rms_error_rad'], 'stable': summary['stable'],
        'safety_verdict': summary['safety']['verdict'],
        'safe_stops': summary['safety']['safe_stops'],
        'rss_kb_samples': {n: s for n, s in sorted(rss.items())},
    }
    report['failures'] = failures(report, args.max_growth_mb, args.max_log_chunks)
    return report


def failures(report: dict, max_growth_mb: float, max_log_chunks: int) -> list[str]:
    out = []
    # A per-tick log held in memory shows in its chunk count (rehab_node_base.tick_log:
    # 4 while the writer keeps up, one more for each chunk the disk has not taken yet).
    # Not RSS against another node's: under mlockall each process's RSS also holds its
    # threads' locked stacks and its imports (a 3-minute record: the controller 42 MB
    # above the reference node from the start, growing 0.2 MB).
    for name in TICK_LOG_NODES:
        chunks = report['memory'].get(name, {}).get('tick_log_chunks')
        if chunks is None:
            out.append(f'{name}: no tick-log report')
        elif chunks > max_log_chunks:
            out.append(f'{name}: {chunks} tick-log chunks in memory at the end '
                       f'(> {max_log_chunks}: the log is not reaching the disk)')
    if report['exit_code'] not in (0, 3):     # 3: a watchdog trip (a timing loss, counted)
        out.append(f"bringup exited {report['exit_code']}")
    if report['safe_stops']:
        out.append(f"safety: {len(report['safe_stops'])} stop(s): {report['safe_stops']}")
    for name, m in report['memory'].items():
        if m['growth_mb'] is None:
            out.append(f'{name}: no RSS after the first minute and at the end')
        elif m['growth_mb'] > max_growth_mb:
            out.append(f"{name}: RSS grew {m['growth_mb']:.1f} MB from the first minute to "
                       f"the end (> {max_growth_mb:g} MB)")
    out += [f'drift: {d}' for d in report['drift']]
    out += [f'loss: {k} {v}' for k, v in report['data_losses'].items() if v]
    if report['data_losses']['recorder_dropped'] is None:
        out.append('loss: the recording could not be checked (no recording report)')
    return out


def markdown(report: dict) -> str:
    def f(v, fmt='.1f'):
        return '-' if v is None else format(v, fmt)
    lines = [f"{report['minutes']:g} minutes of `bringup.py --clock wall --record` "
             f"(the default wall-clock graph), {report['ticks']} ticks; exit code "
             f"{report['exit_code']}; verdict: "
             f"{'pass' if not report['failures'] else 'FAIL: ' + '; '.join(report['failures'])}.",
             '', '## Memory (RSS)', '',
             '| node | configured [MB] | time starts [MB] | after 1 min [MB] | end [MB] '
             '| growth 1 min -> end [MB] | per hour [MB] |', '|---|---|---|---|---|---|---|']
    for name, m in report['memory'].items():
        lines.append(f"| {name} | {f(m['configure_mb'])} | {f(m['start_mb'])} | "
                     f"{f(m['minute_1_mb'])} | {f(m['end_mb'])} | {f(m['growth_mb'])} | "
                     f"{f(m['growth_mb_per_hour'])} |")
    lines += ['', '## Timing per minute', '',
              '| minute | latency p50 [ms] | p99 [ms] | deadline misses | ticks without a '
              'command |', '|---|---|---|---|---|']
    for m in report['per_minute']:
        lines.append(f"| {m['minute']} | {f(m['latency_p50_ms'], '.3f')} | "
                     f"{f(m['latency_p99_ms'], '.3f')} | {m['deadline_misses']} | "
                     f"{m['ticks_without_command']} |")
    lines += ['', f"Drift: {'; '.join(report['drift']) or 'none'} (the 1 kHz schedule against "
              f"the wall: {report['clock_drift_ms']:.1f} ms).", '', '## Losses', '',
              '| counted | n |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in {**report['data_losses'],
                                              **report['timing_losses']}.items()]
    bag = report['bag_bytes']
    lines += ['', f"Bag: {'-' if bag is None else f'{bag / 1e6:.1f} MB'}.  rms error "
              f"{report['rms_error_rad']} rad, safety verdict {report['safety_verdict']}."]
    return '\n'.join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--mode', default='output_feedback')
    parser.add_argument('--domain-id', type=int, default=95)
    parser.add_argument('--rss-every-s', type=float, default=10.0)
    parser.add_argument('--max-growth-mb', type=float, default=30.0,
                        help='fail when a node\'s RSS grows more than this from the first '
                             'minute to the end [MB]')
    parser.add_argument('--max-log-chunks', type=int, default=8,
                        help='fail when a per-tick log holds more chunks (1024 ticks '
                             'each) in memory at the end')
    parser.add_argument('--json', type=Path, help='write the whole report here')
    parser.add_argument('--keep', type=Path, metavar='DIR',
                        help='keep the node logs (DIR/run) and the bag (DIR/bag) to study '
                             'a failed soak (default: a temporary directory, removed)')
    parser.add_argument('--record', action='store_true',
                        help='write docs/benchmarks/soak.md')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    record = BenchmarkRecord('soak', f'Soak: {args.minutes:g} minutes of the wall-clock '
                                     f'graph') if args.record else None
    report = run_soak(args)
    printable = {k: v for k, v in report.items() if k != 'rss_kb_samples'}
    print(json.dumps(printable, indent=2))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + '\n')
    if record is not None:
        print(f'soak: wrote {record.write(markdown(report))}')
    if report['exit_code'] not in (0, 3):
        return report['exit_code']
    return 1 if report['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
