"""Parameter sweeps (rehab_sweep, scripts/sweep.py): the spec, the table, the backends.

Tier 2 (offline closed loop).  The Dask tests start a real ``dask scheduler`` and two
``dask worker`` processes on 127.0.0.1 and stop them (no nanny: one process per worker,
so killing it loses the worker as a lost machine would).
"""
from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from graphutil import ROOT
from rehab_analysis.summary import summary_differences
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.errors import ConfigError
from rehab_config.schema import load_config
from rehab_sweep.batches import flatten_summary, make_tasks
from rehab_sweep.execute import DaskCluster, InProcess, run_sweep
from rehab_sweep.maps import cell_statistics, write_maps
from rehab_sweep.spec import design_params, load_sweep
from rehab_sweep.table import done_runs, read_table

# not a property of the run: when and where its batch ran
TIMING = ('wall_time_s', 'real_time_factor', 'batch_started_unix_s', 'batch_runs',
          'batch_host', 'batch_cpu_s')

# 2 x 2 axes x 3 seeds; the two laws cannot share a batch, so two groups
SMALL = """
set:
  run.settle_s: 0.2
  run.gains: deployment
  plant.position_noise_std_rad: 0.0001
axes:
  run.mode: [state_feedback, output_feedback]
  run.latency_ms: [0.0, 1.5]
seeds: 3
"""


def sweep_of(text: str = SMALL, duration_s: float = 1.0, **kw):
    return load_sweep(text=text, duration_s=duration_s, **kw)


def rows_by_run(directory) -> dict[int, dict]:
    rows = read_table(directory).to_pylist()
    by_run = {r['run']: r for r in rows}
    assert len(by_run) == len(rows), 'a run written twice'
    return by_run


def same_row(a: dict, b: dict) -> list[str]:
    a = {k: v for k, v in a.items() if k not in TIMING}
    b = {k: v for k, v in b.items() if k not in TIMING}
    return summary_differences(a, b, rel=0.0) + [f'{k}: extra' for k in b.keys() - a.keys()]


# ------------------------------------------------------------------ spec and design
def test_grid_is_the_product_of_the_axes_last_axis_fastest():
    sweep = sweep_of()
    assert [p.params for p in sweep.points] == [
        {'run.mode': 'state_feedback', 'run.latency_ms': 0.0},
        {'run.mode': 'state_feedback', 'run.latency_ms': 1.5},
        {'run.mode': 'output_feedback', 'run.latency_ms': 0.0},
        {'run.mode': 'output_feedback', 'run.latency_ms': 1.5}]
    assert sweep.seeds == [0, 1, 2] and sweep.runs == 12
    assert [c.run.latency_ms for c in sweep.configs] == [0.0, 1.5, 0.0, 1.5]
    # --duration sets the run length; the spec's settle_s stays
    assert {(c.run.duration_s, c.run.settle_s) for c in sweep.configs} == {(1.0, 0.2)}


def test_latin_hypercube_puts_one_point_in_each_stratum_of_every_axis():
    spec = load_sweep(text="""
axes:
  run.latency_ms: {range: [0.0, 10.0]}
  plant.position_noise_std_rad: {range: [0.0, 0.001]}
design: {kind: lhs, points: 8, seed: 3}
""").spec
    points = design_params(spec)
    assert len(points) == 8
    for name, width in (('run.latency_ms', 10.0), ('plant.position_noise_std_rad', 0.001)):
        strata = sorted(int(p[name] / width * 8) for p in points)
        assert strata == list(range(8)), (name, strata)


def test_a_named_axis_sets_its_keys_linearly():
    sweep = sweep_of("""
set: {scenarios.circle.mass_change_time_s: 0.0, run.settle_s: 0.2}
axes:
  payload_kg:
    values: [0.0, 0.5]
    set: {scenarios.circle.mass_change_link_mass_kg: {offset: [2.0, 0.85], scale: [0.0, 1.0]}}
""")
    masses = [c.scenario.mass_change_link_mass_kg.tolist() for c in sweep.configs]
    assert masses == [[2.0, 0.85], [2.0, 1.35]]


@pytest.mark.parametrize(('axes', 'message'), [
    ('run.latency_mss: [1.0]', r'point 0 \(run.latency_mss=1.0\): run.latency_mss: unknown key'),
    ('run.latency_ms: [0.0, fast]',
     r"point 1 \(run.latency_ms='fast'\): run.latency_ms: expected a number, got 'fast'"),
    ('run.gains: [1.0]', r'run.gains: expected a string'),
    ('observer.epsilon: [-0.001]', r'observer.epsilon: expected a positive number'),
    ('run.latency_ms: {value: [1.0]}', r'sweep spec: axes.run.latency_ms.value: unknown key'),
    ('plant.seed: [1, 2]', r'axes.plant.seed: the seeds are `seeds:`'),
])
def test_a_bad_spec_is_refused_naming_the_key(axes, message):
    with pytest.raises(ConfigError, match=message):
        sweep_of(f'axes:\n  {axes}\n')


def test_a_bad_spec_stops_the_script_before_any_run(tmp_path):
    spec = tmp_path / 'bad.yaml'
    spec.write_text('axes:\n  run.latency_ms: [0.0, 2.0]\n  run.mode: [state_feedback, 3]\n')
    out = tmp_path / 'out'
    result = subprocess.run([sys.executable, str(ROOT / 'scripts/sweep.py'), str(spec),
                             '--out', str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert 'run.mode: expected one of' in result.stderr and 'point 1' in result.stderr
    assert not out.exists()         # nothing ran, nothing was written


# ------------------------------------------------------------------ in process
def test_each_row_is_the_single_run_of_its_parameters(tmp_path):
    """The row of (law, latency, seed) equals ClosedLoop on the config built directly."""
    sweep = sweep_of()
    result = run_sweep(sweep, tmp_path, InProcess())
    assert result == {**result, 'runs': 12, 'ran': 12, 'skipped': 0, 'tasks': 2}
    rows = rows_by_run(tmp_path)
    assert sorted(rows) == list(range(12))
    for run in (0, 5, 7, 11):           # both laws, both latencies, several seeds
        row = rows[run]
        cfg = load_config(overrides={
            '/**': {'run': {'mode': row['run.mode'], 'latency_ms': row['run.latency_ms'],
                            'gains': 'deployment', 'duration_s': 1.0, 'settle_s': 0.2}},
            'plant': {'seed': row['plant.seed'], 'position_noise_std_rad': 0.0001}})
        _, summary = ClosedLoop(cfg).run()
        expected = {k: v for k, v in flatten_summary(summary).items() if k not in TIMING}
        # The row comes from the batched engine, whose (2, B) reductions may sum in
        # another order than the single run's: equal to SUMMARY_REL, not bit for bit.
        assert summary_differences(expected, row) == [], run


def test_resume_runs_only_what_is_missing_and_refuses_another_sweep(tmp_path):
    # what runs and what is skipped does not depend on the runs' length: short ones
    short = functools.partial(sweep_of, duration_s=0.4)
    first = run_sweep(short(limit=1), tmp_path, InProcess())
    assert (first['ran'], done_runs(tmp_path)) == (3, {0, 1, 2})
    with pytest.raises(ConfigError, match='--resume to continue'):
        run_sweep(short(), tmp_path, InProcess())
    second = run_sweep(short(), tmp_path, InProcess(), resume=True)
    assert (second['skipped'], second['ran']) == (3, 9)
    assert sorted(rows_by_run(tmp_path)) == list(range(12))
    with pytest.raises(ConfigError, match='holds another sweep'):
        run_sweep(sweep_of(duration_s=0.5), tmp_path, InProcess(), resume=True)


def test_batches_cover_every_run_once_and_split_for_the_workers():
    sweep = sweep_of()
    for workers, sizes in ((1, [6, 6]), (4, [3, 3, 3, 3])):
        tasks = make_tasks(sweep, workers=workers)
        assert sorted(len(t.runs) for t in tasks) == sizes
        runs = [r.index for t in tasks for r in t.runs]
        assert sorted(runs) == list(range(12))
        # one law per batch
        assert all(len({t.points[r.point][1]['run.mode'] for r in t.runs}) == 1 for t in tasks)
    assert sorted(r.index for t in make_tasks(sweep, done={0, 4, 9}) for r in t.runs) == [
        i for i in range(12) if i not in (0, 4, 9)]


@pytest.mark.slow            # every map figure and the page
def test_maps_statistics_and_page(tmp_path):
    rows = [{'_rms_mrad': x, 'stable': s} for x, s in ((1.0, True), (2.0, True), (3.0, False))]
    stats = cell_statistics(rows)
    # mean 2, sd 1, t(0.975, 2) = 4.303: half-width 4.303 / sqrt(3)
    assert stats['stable_share'] == pytest.approx(2 / 3)
    assert stats['median_rms_mrad'] == 2.0 and stats['mean_rms_mrad'] == 2.0
    assert stats['ci95_rms_mrad'] == pytest.approx(4.303 / math.sqrt(3))
    text = SMALL + 'maps: {heatmap: [run.latency_ms, run.mode], line: [run.latency_ms]}\n'
    sweep = sweep_of(text)
    run_sweep(sweep, tmp_path, InProcess())
    page = write_maps(sweep, tmp_path)
    figures = sorted(p.name for p in tmp_path.glob('*.png'))
    assert figures == ['heatmap_rms_all.png', 'heatmap_stable_all.png',  # one line plot a law
                       'line_run.latency_ms_output_feedback.png',
                       'line_run.latency_ms_state_feedback.png']
    assert all(f'src="{name}"' in page.read_text() for name in figures)
    assert 'run.latency_ms: [0.0, 1.5]' in page.read_text()      # the spec is on the page


# ------------------------------------------------------------------ Dask
DASK = Path(sys.executable).parent / 'dask'


class Cluster:
    """A real scheduler and two workers on 127.0.0.1, as separate processes."""

    def __init__(self, tmp_path: Path):
        self.procs: dict[str, subprocess.Popen] = {}
        self.env = {**os.environ, 'OPENBLAS_NUM_THREADS': '1',
                    'DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED': 'False'}  # as the guide says
        self.file = tmp_path / 'scheduler.json'
        self.logs = tmp_path

    def start(self, name: str, *args: str) -> None:
        log = (self.logs / f'{name}.log').open('w')
        self.procs[name] = subprocess.Popen([str(DASK), *args], stdout=log, stderr=log,
                                            env=self.env, start_new_session=True)

    def __enter__(self) -> Cluster:
        self.start('scheduler', 'scheduler', '--host', '127.0.0.1', '--port', '0',
                   '--no-dashboard', '--scheduler-file', str(self.file))
        deadline = time.monotonic() + 60
        while not self.file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert self.file.exists(), (self.logs / 'scheduler.log').read_text()
        self.address = json.loads(self.file.read_text())['address']
        for name in ('w1', 'w2'):
            self.start(name, 'worker', self.address, '--name', name, '--nthreads', '1',
                       '--no-nanny', '--no-dashboard', '--host', '127.0.0.1')
        from distributed import Client
        self.client = Client(self.address, timeout='30s')
        self.client.wait_for_workers(2, timeout=120)
        return self

    def pid_of(self, name: str) -> int:
        return self.procs[name].pid

    def kill(self, name: str) -> None:
        os.killpg(self.procs[name].pid, signal.SIGKILL)
        self.procs[name].wait(timeout=30)

    def __exit__(self, *exc) -> None:
        self.client.close()
        for proc in self.procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=20)


@pytest.mark.slow            # a Dask cluster of processes
def test_a_dask_cluster_writes_the_rows_of_the_in_process_run(tmp_path):
    sweep = sweep_of()
    run_sweep(sweep, tmp_path / 'local', InProcess())
    local = rows_by_run(tmp_path / 'local')
    with Cluster(tmp_path) as cluster:
        backend = DaskCluster(scheduler=cluster.address)
        try:
            result = run_sweep(sweep, tmp_path / 'dask', backend)
        finally:
            backend.close()
        pids = {cluster.pid_of('w1'), cluster.pid_of('w2')}
    assert result['ran'] == 12 and result['tasks'] == 2
    remote = rows_by_run(tmp_path / 'dask')
    assert sorted(remote) == sorted(local) == list(range(12))
    for run, row in remote.items():
        assert same_row(local[run], row) == [], run
    # the batches ran in the worker processes, not here
    assert {int(r['batch_host'].rsplit(':', 1)[1]) for r in remote.values()} <= pids
    assert all(p.poll() is not None for p in cluster.procs.values())   # none left


@pytest.mark.slow            # a Dask cluster of processes
def test_a_worker_killed_mid_sweep_loses_no_row_and_duplicates_none(tmp_path):
    """Two batches, one per worker: one worker is killed while it runs its batch; the
    scheduler runs that batch again on the other, and every row is written once."""
    sweep = sweep_of(duration_s=4.0)
    with Cluster(tmp_path) as cluster:
        backend = DaskCluster(scheduler=cluster.address)
        outcome: dict = {}

        def sweep_thread():
            try:
                outcome['result'] = run_sweep(sweep, tmp_path / 'dask', backend)
            except BaseException as err:        # reported by the main thread
                outcome['error'] = err

        thread = threading.Thread(target=sweep_thread)
        thread.start()
        try:
            deadline = time.monotonic() + 120
            busy: dict = {}
            while time.monotonic() < deadline and not outcome:
                busy = {w: keys for w, keys in cluster.client.processing().items() if keys}
                if len(busy) == 2:
                    break
                time.sleep(0.05)
            assert len(busy) == 2, f'both workers never ran a batch at once: {outcome}'
            workers = cluster.client.scheduler_info()['workers']
            victim = next(w for w in busy if workers[w]['name'] == 'w1')
            assert not list((tmp_path / 'dask').glob('part-*.parquet'))   # mid-sweep
            cluster.kill('w1')
            thread.join(timeout=600)
        finally:
            thread.join(timeout=600)
            backend.close()
        survivor = cluster.pid_of('w2')
    assert 'error' not in outcome, outcome.get('error')
    assert victim and outcome['result']['ran'] == 12
    rows = rows_by_run(tmp_path / 'dask')
    assert sorted(rows) == list(range(12))            # none missing, none twice
    assert {int(r['batch_host'].rsplit(':', 1)[1]) for r in rows.values()} == {survivor}
    run_sweep(sweep, tmp_path / 'local', InProcess())
    local = rows_by_run(tmp_path / 'local')
    for run, row in rows.items():
        assert same_row(local[run], row) == [], run
