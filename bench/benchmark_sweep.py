#!/usr/bin/env python3
"""Sweep throughput: in process against Dask, and a projection to a cluster.

Writes docs/benchmarks/sweep.md (rehab_analysis.bench_record):

1. a 200-run sweep in process and with ``--workers 2`` (a Dask LocalCluster), runs/s;
   once with one shape (in process: one batch of 200) and once with two laws (two
   shapes of 100 runs: two batches either way);
2. the same batches as tasks on a one-worker LocalCluster against in process, per core;
3. the scheduler's cost per task (no-op tasks) and the set-up cost of a task (configs
   and BatchLoop, outside the engine's tick loop);
4. from these, a projection for 10^5 runs on 64 cores.

    .venv/bin/python bench/benchmark_sweep.py --duration 10
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from rehab_analysis.bench_record import BenchmarkRecord  # noqa: E402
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


def warm(backend) -> None:
    """The workers import the engine once, before the clock starts (a long sweep pays
    this once per worker)."""
    if isinstance(backend, DaskCluster):
        backend.client.run(importlib.import_module, 'rehab_sweep.batches')


def timed_sweep(text: str, duration_s: float, backend) -> tuple[float, int, int]:
    """Wall time of run_sweep (the cluster already up), runs, tasks."""
    sweep = load_sweep(text=text, duration_s=duration_s)
    warm(backend)
    out = Path(tempfile.mkdtemp(prefix='sweep-bench-'))
    try:
        start = time.perf_counter()
        result = run_sweep(sweep, out, backend)
        return time.perf_counter() - start, result['ran'], result['tasks']
    finally:
        shutil.rmtree(out, ignore_errors=True)
        backend.close()


def noop(x):
    return x


def scheduler_overhead_s(tasks: int = 400) -> float:
    """Wall time per no-op task on a 2-worker LocalCluster (submit to result)."""
    backend = DaskCluster(workers=2)
    try:
        client = backend.client
        client.gather(client.map(noop, range(20)))          # warm-up
        start = time.perf_counter()
        client.gather(client.map(noop, range(tasks), pure=False))
        return (time.perf_counter() - start) / tasks
    finally:
        backend.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='benchmark_sweep.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=10.0, metavar='S',
                        help='simulated seconds per run (default 10)')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    record = BenchmarkRecord('sweep', 'Sweep throughput: in process and on Dask')
    rows, figures = [], {}
    for name, text in (('one shape', ONE_SHAPE), ('two shapes', TWO_SHAPES)):
        local = timed_sweep(text, args.duration, InProcess())
        dask = timed_sweep(text, args.duration, DaskCluster(workers=2))
        figures[name] = (local, dask)
        rows.append(f'| {name} | {local[1]} | {local[2]} | {local[0]:.1f} | '
                    f'{local[1] / local[0]:.2f} | {dask[2]} | {dask[0]:.1f} | '
                    f'{dask[1] / dask[0]:.2f} | {local[0] / dask[0]:.2f}x |')
        print(rows[-1], flush=True)

    # the same two batches of 100, in process and as tasks of a one-worker cluster
    sweep = load_sweep(text=ONE_SHAPE, duration_s=args.duration)
    tasks = make_tasks(sweep, workers=2)
    start = time.perf_counter()
    engine_s = 0.0
    for task in tasks:
        rows_of_task = run_task(task)
        engine_s += rows_of_task[0]['wall_time_s']
    inproc_s = time.perf_counter() - start
    setup_per_task_s = (inproc_s - engine_s) / len(tasks)
    one = DaskCluster(workers=1)
    try:
        warm(one)
        start = time.perf_counter()
        one.client.gather([one.client.submit(run_task, t, pure=False) for t in tasks])
        task_s = time.perf_counter() - start
    finally:
        one.close()
    per_core = (f'| in process | {len(tasks)} x {len(tasks[0].runs)} | {inproc_s:.1f} | '
                f'{sweep.runs / inproc_s:.2f} |\n'
                f'| tasks on a 1-worker LocalCluster | {len(tasks)} x {len(tasks[0].runs)} | '
                f'{task_s:.1f} | {sweep.runs / task_s:.2f} |')
    print(per_core, flush=True)
    # control: is there a second core to be had?  The same batch in one plain process,
    # then in two at once (no Dask)
    code = ('import os, sys, time; os.environ["OPENBLAS_NUM_THREADS"] = "1"\n'
            'from rehab_sweep.spec import load_sweep\n'
            'from rehab_sweep.batches import make_tasks, run_task\n'
            f'task = make_tasks(load_sweep(text={ONE_SHAPE!r}, duration_s={args.duration!r}),'
            ' workers=2)[0]\n'
            't = time.perf_counter(); run_task(task); print(time.perf_counter() - t)')
    alone = float(subprocess.run([sys.executable, '-c', code], capture_output=True,
                                 text=True, check=True).stdout)
    pair = [subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
            for _ in range(2)]
    together = [float(p.communicate()[0]) for p in pair]
    control = (f'One 100-run batch in a plain process: {alone:.1f} s alone, '
               f'{together[0]:.1f} and {together[1]:.1f} s as two at once: the machine gave '
               f'two processes {2 * alone / max(together):.2f}x the throughput of one.')
    print(control, flush=True)
    overhead_s = scheduler_overhead_s()
    print(f'scheduler per no-op task {overhead_s * 1e3:.2f} ms, set-up per task '
          f'{setup_per_task_s:.3f} s', flush=True)

    # projection: 10^5 runs of 40 s on 64 single-threaded workers
    n_runs, cores, run_s = 100_000, 64, 40.0
    ticks = int(run_s * 1000)
    b = batch_size(ticks, n_runs, cores)
    # the engine's cost per run at this batch size, from the 100-run batches measured,
    # scaled by run length (the tick loop is the cost) and taken as no worse at b >= 100
    per_run_s = engine_s / sweep.runs * (run_s / args.duration)
    n_tasks = -(-n_runs // b)
    compute_s = n_runs * per_run_s / cores + n_tasks * setup_per_task_s / cores
    scheduler_s = n_tasks * overhead_s
    one_batch_s = b * per_run_s + setup_per_task_s
    total_s = max(compute_s, scheduler_s) + one_batch_s
    projection = '\n'.join([
        f'- batch size b = {b} runs (rehab_sweep.batches.batch_size for {ticks} ticks), '
        f'{n_tasks} tasks;',
        f'- engine cost per 40 s run: {per_run_s:.3f} s of one core (measured at b = '
        f'{len(tasks[0].runs)}, {args.duration:g} s runs, scaled by length; larger '
        'batches cost less per run, so this is an upper bound);',
        f'- set-up per task {setup_per_task_s:.2f} s; scheduler cost per task '
        f'{overhead_s * 1e3:.2f} ms (serial on the scheduler: {scheduler_s:.1f} s in all, '
        f'{100 * scheduler_s / max(compute_s, 1e-9):.2f} % of the compute time);',
        f'- compute {compute_s / 60:.1f} min on {cores} cores, plus one batch for the '
        f'tail ({one_batch_s / 60:.1f} min): **about {total_s / 60:.0f} min**.',
        '', 'Assumptions: 64 cores each as fast as one core here when this machine is '
        'idle (one single-threaded worker per core, no shared memory bandwidth limit), '
        'the scheduler on its own core, the tasks spread evenly (b is chosen so that '
        'every worker gets a batch), no worker lost; the figures above were measured on '
        'a loaded machine, so the per-run cost is pessimistic.'])

    body = '\n'.join([
        f'Runs of {args.duration:g} s (offline, 1 kHz), `--workers 2` = a Dask LocalCluster '
        'of two single-threaded worker processes (no profiler); in process = the default '
        'path. The wall time is that of the sweep once the cluster is up and its workers '
        'have imported the engine (the start-up, a few seconds, is paid once).', '',
        control, '',
        '## A 200-run sweep', '',
        '| sweep | runs | in-process batches | in-process s | runs/s | Dask tasks | '
        'Dask s | runs/s | speed-up |',
        '|---|---|---|---|---|---|---|---|---|', *rows, '',
        'In process, runs of one shape are one batch of 200; on two workers, two batches '
        'of 100, and the engine costs more per run in a smaller batch (its numpy calls '
        'cost the same for 1 run or 200), so one shape gains less than two.', '',
        '## Tasks against the in-process engine, per core', '',
        '| path | batches | s | runs/s |', '|---|---|---|---|', per_core, '',
        f'Ratio (tasks / in process): {inproc_s / task_s:.3f}.', '',
        '## Overheads', '',
        f'- scheduler, per no-op task (2-worker LocalCluster): {overhead_s * 1e3:.2f} ms',
        f'- set-up per task (configs, BatchLoop inputs, summaries; outside the tick loop): '
        f'{setup_per_task_s:.3f} s', '',
        '## Projection: 10^5 runs of 40 s on 64 cores', '', projection])
    path = record.write(body)
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
