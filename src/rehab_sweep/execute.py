"""Where the batches run: in this process, on a Dask LocalCluster, or on a Dask cluster.

Every backend runs the same function (rehab_sweep.batches.run_task) on the same tasks,
so a row does not depend on where it ran.  On Dask one task is one batch; a worker
that is lost takes its running task with it, and the scheduler runs that task again
on another worker (its rows are written once, when it finishes).

The workers run without Dask's statistical profiler: it takes the GIL every 10 ms, and
the engine's tick loop (thousands of small numpy calls) then waits for it, on a loaded
machine at each handover (docs/benchmarks/sweep.md has the figures).  A
cluster's own workers: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``.
"""
from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rehab_sweep.batches import Task, make_tasks, run_task
from rehab_sweep.spec import Sweep
from rehab_sweep.table import TableWriter, claim_directory, done_runs

PROFILER = 'distributed.worker.profile.enabled'

__all__ = ['InProcess', 'DaskCluster', 'SweepProgress', 'run_sweep', 'run_split_batch']


class SweepProgress:
    """``runs 120 / 200 (60 %)  3.1 runs/s  about 26 s left`` on stderr."""

    def __init__(self, total: int, done_before: int = 0, stream=sys.stderr):
        self.total, self.done = total, done_before
        self.start_done = done_before
        self.partial = 0.0
        self.stream = stream
        self.tty = stream.isatty()
        self.start = time.perf_counter()
        self._last = -math.inf

    def runs_finished(self, n: int) -> None:
        self.done += n
        self.partial = 0.0
        self.show(force=self.done >= self.total)

    def batch_fraction(self, runs: float) -> None:
        """Runs of the running batch counted as done so far (in-process only)."""
        self.partial = runs
        self.show()

    def line(self) -> str:
        elapsed = time.perf_counter() - self.start
        done = self.done + self.partial
        rate = (done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = (self.total - done) / rate if rate > 0 else math.inf
        eta = 'time left unknown' if not math.isfinite(left) else f'about {_duration(left)} left'
        return (f'runs {int(done)} / {self.total} ({100 * done / max(1, self.total):.0f} %)  '
                f'{rate:.2f} runs/s  {eta}')

    def show(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last < (0.5 if self.tty else 10.0):
            return
        self._last = now
        self.stream.write(('\r' + self.line() + '\x1b[K') if self.tty else self.line() + '\n')
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f'{seconds:.0f} s'
    if seconds < 5400:
        return f'{seconds / 60:.0f} min'
    return f'{seconds / 3600:.1f} h'


class InProcess:
    """The batches one after the other in this process."""

    workers = 1

    def map(self, tasks: list[Task], progress: SweepProgress | None
            ) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
        for task in tasks:
            report = None
            if progress is not None:
                runs = len(task.runs)

                def report(fraction: float, runs: int = runs) -> None:
                    progress.batch_fraction(fraction * runs)
            yield task, run_task(task, report)

    def close(self) -> None:
        pass


class DaskCluster:
    """A Dask client: ``workers`` starts a LocalCluster of that many single-threaded
    worker processes here; ``scheduler`` (tcp://HOST:PORT) joins a running cluster."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        import dask
        from distributed import Client, LocalCluster
        if (workers is None) == (scheduler is None):
            raise ValueError('DaskCluster: give workers or scheduler, not both')
        self.cluster = None
        if workers is not None:
            with dask.config.set({PROFILER: False}):     # the workers take this config
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                            processes=True, host='127.0.0.1',
                                            dashboard_address=':0', silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler, timeout='30s')
        self.workers = max(1, sum(w['nthreads'] for w in
                                  self.client.scheduler_info()['workers'].values()))

    def map(self, tasks: list[Task], progress: SweepProgress | None
            ) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
        from distributed import as_completed
        futures = {self.client.submit(run_task, task, pure=False): task for task in tasks}
        for future in as_completed(futures):
            yield futures[future], future.result()

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _run_part(cfgs: list, keep_trajectories: bool):
    from rehab_closed_loop.batch import BatchLoop
    return BatchLoop(cfgs).run(keep_trajectories=keep_trajectories)


def run_split_batch(cfgs: list, workers: int, keep_trajectories: bool = True
                    ) -> tuple[list | None, list[dict]]:
    """``BatchLoop(cfgs).run()`` split into ``workers`` batches on a Dask LocalCluster of
    that many processes (simulate.py --seeds N --workers W); the runs are independent,
    so the results are those of one batch.  Without ``keep_trajectories`` only the
    summaries cross the process boundary."""
    import numpy as np
    workers = max(1, min(int(workers), len(cfgs)))
    bounds = np.linspace(0, len(cfgs), workers + 1).round().astype(int)
    parts = [list(cfgs[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    cluster = DaskCluster(workers=workers)
    try:
        futures = [cluster.client.submit(_run_part, part, keep_trajectories, pure=False)
                   for part in parts]
        results = cluster.client.gather(futures)
    finally:
        cluster.close()
    trajs = [t for part in results for t in part[0]] if keep_trajectories else None
    return trajs, [s for part in results for s in part[1]]


def run_sweep(sweep: Sweep, out: str | Path, backend: InProcess | DaskCluster,
              resume: bool = False, progress: SweepProgress | None = None,
              on_rows: Callable[[list[dict]], None] | None = None) -> dict[str, Any]:
    """Run the sweep's runs not yet in ``out`` and write their rows as batches finish.

    Returns counts and times: runs (of the design), skipped (already there), ran,
    tasks, wall_s."""
    out = Path(out)
    claim_directory(out, sweep.digest, sweep.text, resume)
    done = done_runs(out) if resume else set()
    wanted = {sweep.run_index(p.index, s) for p in sweep.points for s in range(len(sweep.seeds))}
    skipped = len(done & wanted)
    tasks = make_tasks(sweep, done, workers=backend.workers)
    writer = TableWriter(out)
    if progress is not None:
        progress.total, progress.done = len(wanted), skipped
        progress.start_done = skipped
    written: set[int] = set()
    start = time.perf_counter()
    for _task, rows in backend.map(tasks, progress):
        runs = {r['run'] for r in rows}
        if runs & written or runs & done:
            raise RuntimeError(f'sweep: runs {sorted(runs & (written | done))} came back '
                               f'twice')   # cannot happen: each task is yielded once
        writer.write(rows)
        written |= runs
        if progress is not None:
            progress.runs_finished(len(rows))
        if on_rows is not None:
            on_rows(rows)
    if progress is not None:
        progress.close()
    return {'runs': len(wanted), 'skipped': skipped, 'ran': len(written),
            'tasks': len(tasks), 'wall_s': time.perf_counter() - start}
