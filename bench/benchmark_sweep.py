#!/usr/bin/env python3
"""Sweep throughput: in process against Dask, and a projection to a cluster.

With --write-docs writes docs/benchmarks/sweep.md (rehab_analysis.bench_record).  The
machine is shared, so every comparison is interleaved (A, B, A, B, ...) in this one run,
and every batch's CPU time is read too (the table's ``batch_cpu_s``): the wall-time ratio
says what a user got, the CPU-time ratio what the path itself costs, whatever the load.

1. the engine's cost per tick against the batch size (CPU time, one process): the
   affine fit a + c * b bounds what splitting one batch over two workers can gain;
2. a 200-run sweep in process and with ``--workers 2`` (a Dask LocalCluster), runs/s;
   once with one shape (in process: one batch of 200, on two workers two of 100) and
   once with two laws (two shapes of 100 runs: two batches either way);
3. the same batches in process and as tasks on a one-worker LocalCluster, per core;
4. the scheduler's cost per task (no-op tasks) and the set-up cost of a task;
5. from these, a projection for 10^5 runs on 64 cores.

    .venv/bin/python bench/benchmark_sweep.py --duration 5 --repeats 3
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import importlib
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from rehab_analysis.bench_record import BenchmarkRecord  # noqa: E402
from rehab_closed_loop.batch import BatchLoop, seed_configs  # noqa: E402
from rehab_sweep.batches import batch_size, make_tasks, run_task  # noqa: E402
from rehab_sweep.execute import DaskCluster, InProcess, run_sweep  # noqa: E402
from rehab_sweep.spec import load_sweep  # noqa: E402

ONE_SHAPE = """
description: 200 runs of one shape (output feedback, deployment gains)
set: {run.mode: output_feedback, run.gains: deployment,
      scenarios.circle.mass_change_time_s: 0.0}
axes:
  run.latency_ms: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]
  payload_kg:
    values: [0.0, 0.25, 0.5, 0.75, 1.0]
    set: {scenarios.circle.mass_change_link_mass_kg: {offset: [2.0, 0.85], scale: [0.0, 1.0]}}
seeds: 4
"""
TWO_SHAPES = """
description: 200 runs of two shapes (two laws, deployment gains)
set: {run.gains: deployment}
axes:
  run.mode: [state_feedback, output_feedback]
  run.latency_ms: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]
seeds: 10
"""
SIZES = (1, 25, 50, 100, 200)


def load1() -> float:
    return os.getloadavg()[0]


def autogroup_note() -> str:
    """Linux's autogroup gives each session one equal share of the CPUs, however many
    processes it runs: under other sessions' load, two workers share one session's part."""
    try:
        enabled = Path('/proc/sys/kernel/sched_autogroup_enabled').read_text().strip()
        group = Path('/proc/self/autogroup').read_text().split()[0]
    except OSError:
        return 'Scheduler autogroup: unknown (no /proc/sys/kernel/sched_autogroup_enabled).'
    if enabled != '1':
        return 'Scheduler autogroup: off (every process competes on its own).'
    return (f'Scheduler autogroup: **on** (this benchmark and its workers are all in '
            f'{group}). The kernel shares the CPUs between sessions first, so while other '
            'sessions are busy, a second worker in this session does not get a second '
            'share: the in-process run and the two workers draw on the same one.')


def engine_cost(duration_s: float) -> tuple[float, float, list[tuple[int, float]]]:
    """CPU seconds per tick of one batch against its size b; fit a + c * b."""
    base = load_sweep(text=ONE_SHAPE, duration_s=duration_s).configs[0]
    points = []
    for b in SIZES:
        loop = BatchLoop(seed_configs(base, list(range(b))))
        start = time.process_time()
        loop.run(keep_trajectories=False)
        points.append((b, (time.process_time() - start) / base.ticks))
    c, a = np.polyfit([b for b, _ in points], [t for _, t in points], 1)
    return float(a), float(c), points


def timed_sweep(text: str, duration_s: float, backend) -> dict:
    """Wall time of run_sweep (the cluster already up and warm), CPU time of its
    batches, runs, tasks, the load average at the start."""
    sweep = load_sweep(text=text, duration_s=duration_s)
    out = Path(tempfile.mkdtemp(prefix='sweep-bench-'))
    cpu = []
    load = load1()
    try:
        start = time.perf_counter()
        result = run_sweep(sweep, out, backend,
                           on_rows=lambda rows: cpu.append(rows[0]['batch_cpu_s']))
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {'wall': wall, 'cpu': sum(cpu), 'runs': result['ran'], 'tasks': result['tasks'],
            'load': load}


def warm(backend: DaskCluster) -> None:
    """The workers import the engine and run one small batch before the clock starts
    (a long sweep pays this once per worker)."""
    backend.client.run(importlib.import_module, 'rehab_sweep.batches')
    task = make_tasks(load_sweep(text=TWO_SHAPES, duration_s=0.05), workers=1)[0]
    backend.client.gather([backend.client.submit(run_task, task, pure=False)
                           for _ in range(backend.workers)])


def noop(x):
    return x


def scheduler_overhead_s(backend: DaskCluster, tasks: int = 400) -> float:
    """Wall time per no-op task on the cluster (submit to result)."""
    client = backend.client
    client.gather(client.map(noop, range(20)))          # warm-up
    start = time.perf_counter()
    client.gather(client.map(noop, range(tasks), pure=False))
    return (time.perf_counter() - start) / tasks


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='benchmark_sweep.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=5.0, metavar='S',
                        help='simulated seconds per run (default 5)')
    parser.add_argument('--repeats', type=int, default=3, metavar='N',
                        help='interleaved repeats of each comparison (default 3)')
    BenchmarkRecord.add_argument(parser, 'sweep')
    return parser


def sweep_section(args) -> tuple[list[str], dict]:
    """The 200-run sweeps, in process and on two workers, interleaved."""
    two = DaskCluster(workers=2)
    warm(two)
    found = {name: {'in process': [], 'dask': []} for name in ('one shape', 'two shapes')}
    try:
        for rep in range(args.repeats):
            for name, text in (('one shape', ONE_SHAPE), ('two shapes', TWO_SHAPES)):
                local = timed_sweep(text, args.duration, InProcess())
                dask = timed_sweep(text, args.duration, two)
                found[name]['in process'].append(local)
                found[name]['dask'].append(dask)
                print(f'{name} #{rep + 1}: in process {local["wall"]:.1f} s '
                      f'(load {local["load"]:.1f}), 2 workers {dask["wall"]:.1f} s '
                      f'(load {dask["load"]:.1f}): {local["wall"] / dask["wall"]:.2f}x, '
                      f'CPU {local["cpu"]:.1f} / {dask["cpu"]:.1f} s', flush=True)
        overhead = scheduler_overhead_s(two)
    finally:
        two.close()
    rows = []
    for name, paths in found.items():
        local, dask = paths['in process'], paths['dask']
        ratios = [a['wall'] / b['wall'] for a, b in zip(local, dask, strict=True)]
        cpu_ratio = sum(a['cpu'] for a in local) / sum(b['cpu'] for b in dask)
        share = statistics.median(b['cpu'] / (2 * b['wall']) for b in dask)
        runs = local[0]['runs']
        rows.append(
            f'| {name} | {runs} | {local[0]["tasks"]} | '
            f'{statistics.median(runs / a["wall"] for a in local):.2f} | {dask[0]["tasks"]} | '
            f'{statistics.median(runs / b["wall"] for b in dask):.2f} | '
            f'{" ".join(f"{r:.2f}" for r in ratios)} | **{statistics.median(ratios):.2f}x** | '
            f'{cpu_ratio:.2f} | {100 * share:.0f} % |')
    return rows, {'overhead_s': overhead, 'found': found}


def per_task_section(args) -> dict:
    """The two 100-run batches of one shape, each in process then on a one-worker
    cluster, interleaved; wall and CPU time."""
    sweep = load_sweep(text=ONE_SHAPE, duration_s=args.duration)
    tasks = make_tasks(sweep, workers=2)
    one = DaskCluster(workers=1)
    warm(one)
    got = {'in process': [], 'task': [], 'setup': []}
    try:
        for _rep in range(args.repeats):
            for task in tasks:
                start = time.perf_counter()
                rows = run_task(task)
                wall = time.perf_counter() - start
                got['in process'].append((wall, rows[0]['batch_cpu_s'], load1()))
                got['setup'].append(wall - rows[0]['wall_time_s'])
                start = time.perf_counter()
                rows = one.client.submit(run_task, task, pure=False).result()
                got['task'].append((time.perf_counter() - start, rows[0]['batch_cpu_s'],
                                    load1()))
    finally:
        one.close()
    runs = sum(len(t.runs) for t in tasks) * args.repeats
    return {'tasks': tasks, 'runs': runs, **got}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    record = BenchmarkRecord('sweep', 'Sweep throughput: in process and on Dask')

    a, c, points = engine_cost(args.duration)
    ceiling = (a + 200 * c) / (a + 100 * c)
    print(f'engine CPU per tick: {a * 1e6:.0f} us + {c * 1e6:.2f} us per run; '
          f'one shape on two workers gains at most {ceiling:.2f}x', flush=True)
    sweep_rows, found = sweep_section(args)
    overhead_s = found['overhead_s']
    per = per_task_section(args)
    wall_in = sum(w for w, _, _ in per['in process'])
    wall_task = sum(w for w, _, _ in per['task'])
    cpu_in = sum(x for _, x, _ in per['in process'])
    cpu_task = sum(x for _, x, _ in per['task'])
    pair_ratios = [i[0] / t[0] for i, t in zip(per['in process'], per['task'], strict=True)]
    setup_per_task_s = statistics.median(per['setup'])
    loads = [x for _, _, x in per['in process'] + per['task']]
    print(f'per task: wall ratio {wall_in / wall_task:.3f}, CPU ratio {cpu_in / cpu_task:.3f}; '
          f'scheduler per no-op task {overhead_s * 1e3:.2f} ms; set-up per task '
          f'{setup_per_task_s:.3f} s', flush=True)

    # projection: 10^5 runs of 40 s on 64 single-threaded workers, from the CPU-time
    # cost model (a core of the cluster as a core here when it is not shared)
    n_runs, cores, run_s = 100_000, 64, 40.0
    ticks = int(run_s * 1000)
    b = batch_size(ticks, n_runs, cores)
    per_run_s = (a / b + c) * ticks
    n_tasks = -(-n_runs // b)
    compute_s = (n_runs * per_run_s + n_tasks * setup_per_task_s) / cores
    scheduler_s = n_tasks * overhead_s
    one_batch_s = b * per_run_s + setup_per_task_s
    waves = -(-n_tasks // cores)
    total_s = max(waves * one_batch_s, scheduler_s)
    projection = '\n'.join([
        f'- batch size b = {b} runs (rehab_sweep.batches.batch_size for {ticks} ticks), '
        f'{n_tasks} tasks, {waves} waves of {cores};',
        f'- engine cost per 40 s run at b = {b}: (a / b + c) x {ticks} ticks = '
        f'{per_run_s:.3f} s of one core (the CPU-time fit above);',
        f'- set-up per task {setup_per_task_s:.2f} s; scheduler cost per task '
        f'{overhead_s * 1e3:.2f} ms (serial on the scheduler: {scheduler_s:.1f} s in all, '
        f'{100 * scheduler_s / max(compute_s, 1e-9):.2f} % of the compute time);',
        f'- one batch {one_batch_s / 60:.1f} min; {waves} waves: **about '
        f'{total_s / 60:.0f} min** (the ideal even spread, {compute_s / 60:.1f} min, is '
        'not reachable with whole batches).',
        '', 'Assumptions: each of the 64 cores as fast as one core here running alone (one '
        'single-threaded worker per core, no shared memory-bandwidth limit), the scheduler '
        'on its own core, the engine cost of the CPU-time fit (measured on 5 s runs, '
        'scaled by the tick count), no worker lost.'])

    cost_rows = '\n'.join(f'| {b} | {t * 1e6:.0f} | {t * 1e6 / b:.1f} |' for b, t in points)
    body = '\n'.join([
        f'Runs of {args.duration:g} s (offline, 1 kHz). `--workers 2` = a Dask LocalCluster '
        'of two single-threaded worker processes (no profiler); in process = the default '
        'path. Each comparison was repeated '
        f'{args.repeats} times, interleaved, in this one run; wall times are those of the '
        'sweep once the cluster is up and its workers are warm (the start-up, a few '
        'seconds, is paid once). CPU times are the processes\' own (`batch_cpu_s`).', '',
        autogroup_note(), '',
        '## The engine against the batch size (CPU time, one process)', '',
        '| runs in the batch b | CPU per tick, us | per run and tick, us |',
        '|---|---|---|', cost_rows, '',
        f'Fit: **{a * 1e6:.0f} us + {c * 1e6:.2f} us x b** per tick. The fixed part is the '
        'numpy calls of a tick, paid once per batch whatever its size. Two workers that '
        'each run half of one batch pay it twice, so for one shape of 200 runs they can '
        f'gain at most (a + 200c) / (a + 100c) = **{ceiling:.2f}x**, even on two free '
        'cores. Runs of two shapes are two batches either way and can gain 2x.', '',
        '## A 200-run sweep', '',
        '| sweep | runs | in-process batches | in process runs/s | Dask tasks | 2 workers '
        'runs/s | speed-up of each repeat | median | CPU ratio (in process / Dask) | '
        'share of the 2 cores the workers got |',
        '|---|---|---|---|---|---|---|---|---|---|', *sweep_rows, '',
        '## Tasks against the in-process engine, per core', '',
        f'{len(per["tasks"])} batches of {len(per["tasks"][0].runs)} runs, each in '
        f'process and then as a task of a one-worker LocalCluster, {args.repeats} times '
        f'(load average {min(loads):.1f} to {max(loads):.1f} over it).', '',
        '| | in process | task | ratio (in process / task) |', '|---|---|---|---|',
        f'| wall s | {wall_in:.1f} | {wall_task:.1f} | {wall_in / wall_task:.3f} |',
        f'| CPU s | {cpu_in:.1f} | {cpu_task:.1f} | {cpu_in / cpu_task:.3f} |',
        f'| wall ratio of each pair | | | {" ".join(f"{r:.2f}" for r in pair_ratios)} |', '',
        '## Overheads', '',
        f'- scheduler, per no-op task (2-worker LocalCluster): {overhead_s * 1e3:.2f} ms',
        f'- set-up per task (configs, BatchLoop inputs, summaries; outside the tick loop, '
        f'median): {setup_per_task_s:.3f} s', '',
        '## Projection: 10^5 runs of 40 s on 64 cores', '', projection])
    record.publish(body, args.write_docs)
    return 0


if __name__ == '__main__':
    sys.exit(main())
