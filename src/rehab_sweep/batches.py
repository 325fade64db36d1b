"""Runs of the same shape grouped into batches of the batched engine; one task each.

Which runs can share a batch is rehab_closed_loop.batch's rule (BatchLoop raises
BatchConfigError otherwise), so it is asked, not restated: an axis two of whose values
cannot share a batch (the law, the observer's epsilon, the network's centres...) splits
the runs into groups, one per combination of such values.  Should a batch still be
refused (an interaction of two axes), its task runs each point's seeds as a batch of
their own, which always works (they differ in plant.seed only).

Batch size: the engine's cost per run falls with the batch size (its numpy calls cost
the same for 1 run or 200), so batches are as large as memory allows
(``RUN_TICKS_PER_BATCH``: the per-tick logs are ~64 bytes per run and tick), capped at
``MAX_RUNS_PER_BATCH``, and split evenly so that each worker gets work.
"""
from __future__ import annotations

import json
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rehab_closed_loop.batch import BatchConfigError, BatchLoop, seed_configs
from rehab_config.schema import StackConfig
from rehab_sweep.spec import SEED_KEY, Sweep, axis_keys, merge_point

__all__ = ['Run', 'Task', 'make_tasks', 'run_task', 'shape_groups', 'batch_size',
           'MAX_RUNS_PER_BATCH', 'RUN_TICKS_PER_BATCH']

MAX_RUNS_PER_BATCH = 256
RUN_TICKS_PER_BATCH = 10_000_000      # 250 runs of 40 s at 1 kHz, ~0.64 GB of logs


@dataclass(frozen=True)
class Run:
    index: int                        # row number in the design (point, seed) order
    point: int
    seed: int


@dataclass(frozen=True)
class Task:
    """One batch: what a worker needs to build its configs and run them."""

    base_tree: dict
    points: dict[int, tuple[dict, dict]]   # point -> (dotted keys, axis values)
    runs: tuple[Run, ...]


def _splits(sweep: Sweep, name: str) -> bool:
    """Whether values of axis ``name`` (alone, over the base) cannot share a batch; a
    rule of the engine is about a config field being equal, so two values tell."""
    axis = sweep.spec.axes[name]
    values = list({json.dumps(p.params[name]): p.params[name] for p in sweep.points}.values())
    values = values[:2]
    if len(values) < 2:
        return False
    try:
        cfgs = [merge_point(sweep.base_tree, axis_keys(name, axis, v)) for v in values]
        BatchLoop(cfgs)
    except (BatchConfigError, ValueError):
        return True
    return False


def shape_groups(sweep: Sweep) -> list[list[int]]:
    """Point indices grouped so that the runs of a group can share a batch."""
    splitting = [name for name in sweep.axis_names if _splits(sweep, name)]
    groups: dict[str, list[int]] = {}
    for p in sweep.points:
        key = json.dumps([p.params[name] for name in splitting])
        groups.setdefault(key, []).append(p.index)
    return list(groups.values())


def batch_size(ticks: int, runs: int, workers: int) -> int:
    """Runs per batch: memory and the cap, but no fewer batches than workers."""
    by_memory = max(1, RUN_TICKS_PER_BATCH // max(1, ticks))
    return max(1, min(MAX_RUNS_PER_BATCH, by_memory, math.ceil(runs / max(1, workers))))


def make_tasks(sweep: Sweep, done: set[int] = frozenset(), workers: int = 1) -> list[Task]:
    """The runs not in ``done``, as tasks of one batch each (largest first)."""
    groups = shape_groups(sweep)
    todo = [[Run(sweep.run_index(p, s), p, seed) for p in members
             for s, seed in enumerate(sweep.seeds)] for members in groups]
    todo = [[r for r in runs if r.index not in done] for runs in todo]
    total = sum(len(runs) for runs in todo)
    tasks = []
    for runs in todo:
        if not runs:
            continue
        ticks = sweep.configs[runs[0].point].ticks
        size = batch_size(ticks, total, workers)
        chunks = math.ceil(len(runs) / size)
        bounds = np.linspace(0, len(runs), chunks + 1).round().astype(int)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            part = tuple(runs[a:b])
            points = {r.point: (sweep.points[r.point].keys, sweep.points[r.point].params)
                      for r in part}
            tasks.append(Task(sweep.base_tree, points, part))
    tasks.sort(key=lambda t: -len(t.runs) * sweep.configs[t.runs[0].point].ticks)
    return tasks


def _column_value(value: Any) -> Any:
    """An axis value as a table cell: numbers as floats, lists as JSON text."""
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    return json.dumps(value)


def flatten_summary(summary: dict) -> dict[str, Any]:
    """A summary (rehab_analysis.summary) as flat columns: a list ``x`` becomes
    ``x_1, x_2, ...`` (joints), a None value is left out."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        if isinstance(value, list):
            for j, v in enumerate(value, 1):
                out[f'{key}_{j}'] = math.nan if v is None else float(v)
        elif value is not None:
            out[key] = value
    return out


def _run_batch(cfgs: list[StackConfig], progress: Callable[[float], None] | None
               ) -> list[dict]:
    batch = BatchLoop(cfgs)
    callback = None
    if progress is not None:
        callback = lambda k, n, log, row: progress(k / n)   # noqa: E731
    with np.errstate(over='ignore', invalid='ignore'):    # unstable runs may overflow
        _, summaries = batch.run(progress=callback, progress_every=max(1, batch.ticks // 50),
                                 keep_trajectories=False)
    return summaries


def run_task(task: Task, progress: Callable[[float], None] | None = None
             ) -> list[dict[str, Any]]:
    """Run one task as one batch; one row per run (its parameters and its summary).

    ``progress(fraction)`` is called as the batch advances (in-process display)."""
    configs: dict[int, StackConfig] = {}
    for run in task.runs:
        if run.point not in configs:
            configs[run.point] = merge_point(task.base_tree, task.points[run.point][0])
    cfgs = [seed_configs(configs[run.point], [run.seed])[0] for run in task.runs]
    started = time.time()
    cpu_start = time.process_time()
    try:
        summaries = _run_batch(cfgs, progress)
    except BatchConfigError:
        summaries = [None] * len(cfgs)
        for point in configs:
            mine = [i for i, run in enumerate(task.runs) if run.point == point]
            for i, summary in zip(mine, _run_batch([cfgs[i] for i in mine], None),
                                  strict=True):
                summaries[i] = summary
    cpu_s = time.process_time() - cpu_start
    host = f'{socket.gethostname()}:{os.getpid()}'
    rows = []
    for run, summary in zip(task.runs, summaries, strict=True):
        params = task.points[run.point][1]
        row: dict[str, Any] = {'run': run.index, 'point': run.point, SEED_KEY: run.seed}
        row.update({name: _column_value(v) for name, v in params.items()})
        row.update(flatten_summary(summary))
        row['batch_runs'] = len(task.runs)
        row['batch_started_unix_s'] = started
        # the CPU time of the whole process over the batch (on a worker, its own
        # threads too), so a batch's cost can be told from the machine's load
        row['batch_cpu_s'] = cpu_s
        row['batch_host'] = host     # which machine and process ran it (a bad node shows)
        rows.append(row)
    return rows

