#!/usr/bin/env python3
"""Benchmark the node graph: message budget, CPU per tick, lockstep RTF, wall-clock timing.

    .venv/bin/python bench/benchmark_graph.py               # the full table, ~4-5 min
    .venv/bin/python bench/benchmark_graph.py --quick       # short runs, ~2 min

Runs, each through scripts/bringup.py in its own ROS domain:

* lockstep (sim clock), output feedback, in each layout (``--layouts``): separate
  processes (also all pinned to CPU 1, ``--cpus 1``) and --composed; state feedback
  and model-based, separate: real-time factor, deliveries per tick (every message
  delivered to a subscriber, counted by the receiving node), CPU per tick of every
  node process (utime + stime from /proc/<pid>/stat, sampled while time runs);
* wall clock, per layout, real-time settings on, ``--wall-runs`` runs (the figure is
  the run with the median p99, since one run's tail can be the host's: the steal time
  of each run is printed): sample-to-command latency p50/p99/max, share of periods
  within 1 +- 0.5 ms, deadline misses;
* --plant external against examples/minimal_driver.py, per layout (``--composed`` is
  then the control process beside the driver, since our side has no plant): the share
  of driver samples answered by a command (its stamp in the label) and the tracking rms;
* in process, no graph: what the /reference horizon costs each time it is sent (the
  reference node's encode, the controller's decode and hold), since the controller
  does it in the thread that answers the samples.

Figures are measured, never asserted: they depend on the machine and its load, which
is printed with them.  The tables are Markdown, ready for the README.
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
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'src'))
from _graph import graph_env  # noqa: E402
from rehab_analysis.bench_record import BenchmarkRecord  # noqa: E402
from rehab_bringup.nodes import module_of  # noqa: E402
from rehab_controller.input_sync import ReferenceHorizon  # noqa: E402
from rehab_controller.reference_node import HORIZON_TICKS, RESEND_TICKS  # noqa: E402
from rehab_msgs_py import topics  # noqa: E402

CLK_TCK = os.sysconf('SC_CLK_TCK')
NODES = ('plant', 'reference', 'observer', 'controller', 'composed')
LAYOUT_FLAGS = {'separate': [], 'composed': ['--composed'],
                # the same four processes, all on one CPU: no hop of the chain wakes the
                # other CPU (lockstep only: the wall clock needs both)
                'pinned': ['--cpus', '1']}
# Who publishes each topic (for the delivery table) and the critical path of a tick.
PUBLISHER = {'/joint_states': 'plant', '/clock': 'plant', '/interaction_wrench': 'plant',
             '/plant/ground_truth': 'plant', '/reference': 'reference',
             '/observer/joint_states': 'observer', '/effort_controller/commands': 'controller',
             '/controller/status': 'controller'}
CRITICAL = {
    'output_feedback': {('/joint_states', 'observer'), ('/observer/joint_states', 'controller'),
                        ('/effort_controller/commands', 'plant')},
    'state_feedback': {('/joint_states', 'controller'), ('/effort_controller/commands', 'plant')},
    'model_based': {('/joint_states', 'controller'), ('/interaction_wrench', 'controller'),
                    ('/effort_controller/commands', 'plant')},
}
NOT_PER_TICK = ('/rehab/', '/diagnostics')



def node_pids(run_dir: Path) -> dict[str, int]:
    """Node name -> pid of the processes whose command line mentions run_dir."""
    out = {}
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            cmd = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        text = b' '.join(cmd).decode(errors='replace')
        if str(run_dir) not in text or '-m' not in text:
            continue
        for name in NODES:
            module = 'rehab_bringup.composed' if name == 'composed' else module_of(name)
            if f'-m {module} ' in text:
                out[name] = int(pid)
    return out


def cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK     # utime + stime


def log_has(path: Path, text: str) -> bool:
    return path.exists() and text in path.read_text(errors='replace')


def run_bringup(extra: list[str], domain_id: int, run_dir: Path,
                driver_s: float | None = None) -> dict:
    """One bringup run; CPU of each node process between 'time starts' and the end."""
    summary_path = run_dir / 'summary.json'
    run_dir.mkdir(parents=True)
    cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--quiet',
           '--domain-id', str(domain_id), '--run-dir', str(run_dir),
           '--summary-json', str(summary_path), *extra]
    env = graph_env(domain_id)
    driver = None
    if driver_s is not None:
        driver = subprocess.Popen([sys.executable, str(ROOT / 'examples' / 'minimal_driver.py'),
                                   '--duration', str(driver_s), '--stats',
                                   str(run_dir / 'driver.json'), '--rt-priority', '80'],
                                  env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    started = 'time starts' if driver is None else 'connected; ready'
    start_log = run_dir / ('plant.log' if driver is None else 'controller.log')
    if '--composed' in extra:
        start_log = run_dir / 'composed.log'
    base: dict[str, float] = {}
    last: dict[str, float] = {}
    t0 = t1 = None
    pids: dict[str, int] = {}
    while proc.poll() is None:
        time.sleep(0.1)
        if t0 is None and log_has(start_log, started):
            # once: the node processes stay for the run, and reading every process's
            # /proc/<pid>/cmdline ten times a second raised the wall-clock latency this
            # measures
            pids = node_pids(run_dir)
            t0 = time.monotonic()
            base = {n: c for n, p in pids.items() if (c := cpu_s(p)) is not None}
        if t0 is not None and not log_has(run_dir / 'plant.log', 'run complete') \
                and not log_has(run_dir / 'composed.log', 'run complete'):
            for n, p in pids.items():
                c = cpu_s(p)
                if c is not None:
                    last[n] = c
            t1 = time.monotonic()
    out, err = proc.communicate()
    if driver is not None:
        try:
            driver.wait(timeout=60)
        except subprocess.TimeoutExpired:
            driver.kill()
            driver.wait()
    if proc.returncode == 3 and summary_path.exists():
        # a safety event (documented exit code): the timing is still a measurement
        print(f'note: bringup {" ".join(extra)} reported a safety event (exit 3); its '
              f'figures are kept', file=sys.stderr)
    elif proc.returncode != 0 or not summary_path.exists():
        raise SystemExit(f'bringup {" ".join(extra)} failed ({proc.returncode}):\n'
                         f'{err[-3000:]}')
    logs = {p.stem: json.loads(p.read_text()) for p in run_dir.glob('*.json')
            if p.stem in (*NODES, 'driver')}
    cpu = {n: last[n] - base[n] for n in last if n in base}
    return {'summary': json.loads(summary_path.read_text()), 'logs': logs, 'cpu_s': cpu,
            'cpu_window_s': (t1 - t0) if t0 and t1 else None}


def deliveries(logs: dict) -> dict[tuple[str, str], int]:
    """(topic, receiving node) -> messages delivered, from each node's own count."""
    out = {}
    for node, log in logs.items():
        for topic, n in (log.get('received') or {}).items():
            if not topic.startswith(NOT_PER_TICK):
                out[(topic, node)] = n
    return out


def ticks_of(run: dict) -> int:
    plant = run['logs'].get('plant') or run['logs'].get('composed') or {}
    return int(plant.get('ticks_completed') or run['summary']['ticks'])


LAYOUT_LABEL = {'separate': 'separate processes',
                'composed': 'composed (one process)',
                'pinned': 'separate processes, all on CPU 1 (--cpus 1)'}


def lockstep(mode: str, seconds: float, layout: str, domain_id: int, tmp: Path) -> dict:
    run = run_bringup(['--mode', mode, '--duration', str(seconds), '--settle',
                       str(min(5.0, seconds / 2)), *LAYOUT_FLAGS[layout]], domain_id,
                      tmp / f'lock_{mode}_{layout}')
    ticks = ticks_of(run)
    window = run['cpu_window_s'] or run['summary']['wall_time_s']
    # CPU was sampled over `window` s of a run of wall_time_s s: scale ticks to it
    ticks_in_window = ticks * min(1.0, window / max(run['summary']['wall_time_s'], 1e-9))
    return {'mode': mode, 'layout': layout, 'ticks': ticks,
            'rtf': run['summary']['real_time_factor'],
            'cpu_us_per_tick': {n: 1e6 * c / max(ticks_in_window, 1)
                                for n, c in run['cpu_s'].items()},
            'deliveries': {f'{t} -> {n}': c / ticks for (t, n), c in
                           sorted(deliveries(run['logs']).items())},
            'critical': {f'{t} -> {n}' for t, n in CRITICAL[mode]}}


def steal_s() -> float:
    """CPU time the hypervisor gave to others, summed over our vCPUs (/proc/stat) [s]."""
    return int(Path('/proc/stat').read_text().split()[8]) / CLK_TCK


def wall(seconds: float, domain_id: int, tmp: Path, realtime: str,
         layout: str = 'separate', number: int = 1) -> dict:
    steal_start = steal_s()
    run = run_bringup(['--clock', 'wall', '--duration', str(seconds), '--settle',
                       str(min(5.0, seconds / 2)), '--realtime', realtime,
                       *LAYOUT_FLAGS[layout]], domain_id,
                      tmp / f'wall_{realtime}_{layout}_{number}')
    s, plant = run['summary'], run['logs']['plant']
    return {'latency_ms': s['timing']['latency_ms'], 'period_ms': s['timing']['period_ms'],
            'within': plant['period_within_1_5ms'], 'misses': s['timing']['deadline_misses'],
            'ticks': plant['ticks_completed'], 'skipped': plant['samples_skipped'],
            'stable': s['stable'], 'rms': s['rms_error_rad'], 'realtime': realtime,
            'layout': layout, 'steal_s': steal_s() - steal_start,
            'cpu_us_per_tick': {n: 1e6 * c / max(plant['ticks_completed'], 1)
                                for n, c in run['cpu_s'].items()}}


def median_p99(runs: list[dict]) -> dict:
    """The run with the median latency p99 (of an odd number of runs: one of them)."""
    return sorted(runs, key=lambda w: w['latency_ms']['p99'])[len(runs) // 2]


def external(seconds: float, domain_id: int, tmp: Path, realtime: str,
             layout: str = 'separate') -> dict:
    flags = LAYOUT_FLAGS[layout]     # against a driver, --composed is our side alone
    run = run_bringup(['--plant', 'external', '--clock', 'wall', '--duration', str(seconds),
                       '--settle', str(min(3.0, seconds / 2)), '--realtime', realtime,
                       *flags], domain_id, tmp / f'external_{layout}', driver_s=seconds + 30)
    d = run['logs'].get('driver', {})
    window = d.get('samples_in_answered_window') or 0
    return {'answered': d.get('samples_answered', 0) / window if window else 0.0,
            'answered_n': d.get('samples_answered'), 'window': window, 'layout': layout,
            'rms': run['summary']['rms_error_rad'], 'stable': run['summary']['stable']}


def horizon_costs(repeat: int = 2000) -> dict[str, float]:
    """The /reference horizon's periodic work, in process (us, best of 5): the reference
    node's encode, and the controller's decode and hold, which run in the thread that
    answers the samples, so a sample arriving then waits for them (every RESEND_TICKS)."""
    dt_ns = 1_000_000
    values = np.random.default_rng(0).normal(size=(3, HORIZON_TICKS, 2))
    first = topics.reference_horizon_cdr(0, 0, dt_ns, *values)
    resent = topics.reference_horizon_cdr(0, RESEND_TICKS, dt_ns, *values)
    decoder = topics.RawDecoder(topics.JOINT_NAMES)
    decoded = [decoder.reference_horizon(buf, dt_ns) for buf in (first, resent)]

    def best(call) -> float:
        return min(timeit.repeat(call, number=repeat, repeat=5)) / repeat * 1e6

    def hold_both():
        horizon = ReferenceHorizon(dt_ns)
        for horizon_msg in decoded:
            horizon.add(*horizon_msg)
    return {'encode (reference node)': best(lambda: topics.reference_horizon_cdr(
                0, 0, dt_ns, *values)),
            'decode (controller)': best(lambda: decoder.reference_horizon(resent, dt_ns)),
            'hold a first horizon, then a re-sent one (half new) (controller)':
                best(hold_both)}


def fmt(v, spec='.3f') -> str:
    return 'n/a' if v is None else format(v, spec)


def fmt_latency(lat: dict) -> str:
    """'p50 / p99 / max' of a latency summary [ms]."""
    return f'{fmt(lat["p50"], ".2f")} / {fmt(lat["p99"], ".2f")} / {fmt(lat["max"], ".1f")}'


def tables_md(results: dict, args) -> str:
    """The tables of the run as Markdown (printed, and the record's body)."""
    lines: list[str] = []
    emit = lines.append
    load = Path('/proc/loadavg').read_text().split()[:3]
    emit(f'\nmachine: {os.cpu_count()} CPUs, load average {results["load_start"]} at the '
          f'start, {" ".join(load)} at the end; rclpy EventsExecutor, Fast DDS')
    emit('\n### Deliveries per tick (lockstep, separate processes; * = critical path)\n')
    emit('| mode | topic -> receiver | per tick |')
    emit('|---|---|---|')
    for r in results['lockstep']:
        if r['layout'] != 'separate':
            continue
        total = crit = 0.0
        for name, n in r['deliveries'].items():
            mark = '*' if name in r['critical'] else ''
            total += n
            crit += n if mark else 0
            emit(f'| {r["mode"]} | {mark}{name} | {n:.3f} |')
        emit(f'| {r["mode"]} | **all / critical path** | **{total:.2f} / {crit:.2f}** |')
    emit('\n### CPU per tick of each node process (lockstep, us; utime+stime from /proc)\n')
    emit('| run | layout | ' + ' | '.join(NODES) + ' | sum | RTF |')
    emit('|---|---|' + '---|' * (len(NODES) + 2))
    for r in results['lockstep']:
        cpu = r['cpu_us_per_tick']
        emit(f'| {r["mode"]} | {LAYOUT_LABEL[r["layout"]]} | ' +
              ' | '.join(fmt(cpu.get(n), '.0f') for n in NODES) +
              f' | {sum(cpu.values()):.0f} | {r["rtf"]:.2f}x |')
    if 'horizon_us' in results:
        emit('\n### The /reference horizon (100 points, re-sent every 50 ticks; in process, '
             'us)\n')
        emit('| step | us |')
        emit('|---|---|')
        for name, us in results['horizon_us'].items():
            emit(f'| {name} | {us:.0f} |')
    emit('\n### Targets (output feedback)\n')
    emit('| figure | layout | measured | target |')
    emit('|---|---|---|---|')
    for r in results['lockstep']:
        if r['mode'] == 'output_feedback':
            emit(f'| lockstep RTF | {LAYOUT_LABEL[r["layout"]]} | {r["rtf"]:.2f}x '
                  f'| >= 1.3 (aim 2.5) |')
            emit(f'| CPU over node processes per lockstep tick | {LAYOUT_LABEL[r["layout"]]} '
                  f'| {sum(r["cpu_us_per_tick"].values()) / 1000:.2f} ms | <= 1.0 ms |')
    for layout in dict.fromkeys(w['layout'] for w in results.get('wall', [])):
        runs = [w for w in results['wall'] if w['layout'] == layout]
        w = median_p99(runs)
        lat, label = w['latency_ms'], LAYOUT_LABEL[layout]
        emit(f'| wall clock sample -> command latency p50 / p99 / max ({args.wall_s:.0f} s, '
              f'realtime {w["realtime"]}; the median p99 of {len(runs)} runs) | {label} | '
              f'{fmt_latency(lat)} ms | p99 <= 1.0 ms |')
        emit(f'| wall clock periods within 1 +- 0.5 ms | {label} | {100 * w["within"]:.2f} % '
              f'({w["misses"]} misses, {w["skipped"]} samples skipped, stable {w["stable"]}) '
              f'| >= 99.9 % |')
    for e in results.get('external', []):
        label = LAYOUT_LABEL[e['layout']]
        emit(f'| external Python driver at 1 kHz: samples answered | {label} '
              f'| {100 * e["answered"]:.2f} % ({e["answered_n"]} of {e["window"]}; rms '
              f'{e["rms"][0]:.4f}, {e["rms"][1]:.4f} rad, stable {e["stable"]}) | >= 99 % |')
    if results.get('wall'):
        emit('\n### Wall-clock runs, each (steal: CPU time the hypervisor gave others '
             'meanwhile, over both vCPUs)\n')
        emit('| layout | run | latency p50 / p99 / max [ms] | deadline misses | steal [s] |')
        emit('|---|---|---|---|---|')
        for i, w in enumerate(results['wall'], 1):
            lat = w['latency_ms']
            emit(f'| {LAYOUT_LABEL[w["layout"]]} | {i} | {fmt_latency(lat)} | {w["misses"]} | '
                 f'{w["steal_s"]:.2f} |')
    return '\n'.join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--lockstep-s', type=float, default=20.0)
    parser.add_argument('--wall-s', type=float, default=60.0)
    parser.add_argument('--wall-runs', type=int, default=3,
                        help='wall-clock runs per layout (the median p99 is the figure)')
    parser.add_argument('--external-s', type=float, default=20.0)
    parser.add_argument('--quick', action='store_true', help='5 s runs (about 2 min)')
    parser.add_argument('--realtime', choices=('on', 'off'), default='on',
                        help='real-time settings for the wall-clock runs')
    parser.add_argument('--domain-id', type=int, default=90, help='first of 10 domain ids')
    parser.add_argument('--layouts', default='both',
                        help='comma-separated: separate (four node processes), composed '
                             '(one process; against a driver, our nodes in one process); '
                             'both = separate,composed (default)')
    parser.add_argument('--json', type=Path)
    BenchmarkRecord.add_argument(parser, 'graph')
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.quick:
        args.lockstep_s = args.wall_s = args.external_s = 5.0
    record = BenchmarkRecord('graph', 'The node graph: messages, CPU, lockstep RTF, '
                             'wall-clock latency, an external driver')
    results: dict = {'lockstep': [], 'wall': [], 'external': [],
                     'load_start': ' '.join(Path('/proc/loadavg').read_text().split()[:3])}
    layouts = tuple(('separate,composed' if args.layouts == 'both' else args.layouts).split(','))
    if unknown := set(layouts) - {'separate', 'composed'}:
        parser.error(f'--layouts: expected separate, composed or both, got {unknown}')
    results['horizon_us'] = horizon_costs()
    d = args.domain_id
    with tempfile.TemporaryDirectory(prefix='rehab_bench_') as tmp:
        tmp = Path(tmp)
        plan = [('output_feedback', args.lockstep_s, layout) for layout in layouts]
        if 'separate' in layouts:
            plan.append(('output_feedback', args.lockstep_s, 'pinned'))
        plan += [('state_feedback', args.lockstep_s / 2, 'separate'),
                 ('model_based', args.lockstep_s / 4, 'separate')]
        for mode, seconds, layout in plan:
            print(f'lockstep {mode} {LAYOUT_LABEL[layout]} {seconds:.0f} s ...', flush=True)
            results['lockstep'].append(lockstep(mode, seconds, layout, d, tmp))
            d += 1
        for layout in layouts:
            print(f'wall clock {args.wall_s:.0f} s, {LAYOUT_LABEL[layout]} ...', flush=True)
            for number in range(1, args.wall_runs + 1):
                results['wall'].append(wall(args.wall_s, d, tmp, args.realtime, layout,
                                            number))
            print(f'external driver {args.external_s:.0f} s, {LAYOUT_LABEL[layout]} ...',
                  flush=True)
            results['external'].append(external(args.external_s, d + 1, tmp, args.realtime,
                                                layout))
            d += 2
    body = tables_md(results, args)
    print(body)
    record.publish(body, args.write_docs)
    if args.json:
        for r in results['lockstep']:
            r['critical'] = sorted(r['critical'])
        args.json.write_text(json.dumps(results, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
