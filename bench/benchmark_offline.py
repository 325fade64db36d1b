#!/usr/bin/env python3
"""Speed of the offline closed loop: whole processes against a reference, the batch, tick parts.

First the targets of issue 17, each a ratio measured in the same run, whole processes
(start-up, imports, summary and exit included): one 40 s output-feedback run
(`simulate.py`) against a straightforward implementation of the paper's equations
(`bench/paper_reference.py`, the same run, best of --repeat each), and `simulate.py --seeds 100`
against 100 such reference runs (100 x the best reference process: the runs are
independent).  The reference's trajectory is compared with the engine's, so the two are
seen to compute the same run.  With --baseline DIR the same processes of another
checkout (with its own .venv) are timed alongside, for a before/after.

Then the batched engine's cost per tick at B = 1, 10 and 100, each law's 40 s loop
(ClosedLoop.run), and one tick's parts by timeit on a representative state.  Nothing is
asserted; targets are reported as met or not met.  With --write-docs the record goes
to docs/benchmarks/offline.md (rehab_analysis.bench_record).

    python bench/benchmark_offline.py [--baseline /work/main] [--json PATH]

Timings depend on what else runs on the machine; the load average is printed with them
and written to the record.  OPENBLAS_CORETYPE is only reported, never changed.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import copy
import json
import math
import os
import platform
import subprocess
import sys
import time
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rehab_analysis.bench_record import BenchmarkRecord
from rehab_analysis.summary import Trajectory
from rehab_closed_loop.batch import BatchLoop, seed_configs
from rehab_closed_loop.loop import ClosedLoop, control, observe, record_tick
from rehab_config.schema import MODES, StackConfig, load_config
from rehab_controller.reference import ReferenceSample

BENCH = Path(__file__).resolve().parent
SCRIPTS = BENCH.parent / 'scripts'
SIMULATE = SCRIPTS / 'simulate.py'
REFERENCE = BENCH / 'paper_reference.py'
ONE_RUN = ['--mode', 'output_feedback', '--scenario', 'circle', '--duration', '40']
PROCESSES = (   # (figure, script, arguments, repeat: None = --repeat)
    ('one 40 s output-feedback run', 'simulate.py', ONE_RUN, None),
    ('  its start-up and exit alone', 'simulate.py',
     ['--mode', 'output_feedback', '--duration', '0.001', '--settle', '0.0005'], None),
    ('100 seeds x 40 s, batched', 'simulate.py', [*ONE_RUN, '--seeds', '100'], 1),
    ('  the same, --workers 2', 'simulate.py', [*ONE_RUN, '--seeds', '100', '--workers', '2'],
     1),
    ('reference: one 40 s run', 'paper_reference.py', ['--duration', '40'], None),
    ('one 40 s output-feedback run, no bytecode cache', 'simulate.py', ONE_RUN, 1),
    ('reference: one 40 s run, no bytecode cache', 'paper_reference.py', ['--duration', '40'],
     1),
)
# The processes run as Python runs by default, with compiled modules cached in __pycache__
# (warmed by one untimed run of each script); the rows "no bytecode cache" run with
# PYTHONDONTWRITEBYTECODE=1, as in an environment that sets it, where every process
# compiles the project's modules again.
NO_CACHE = 'no bytecode cache'
CACHE_ENV = {k: v for k, v in os.environ.items() if k != 'PYTHONDONTWRITEBYTECODE'}
NO_CACHE_ENV = {**CACHE_ENV, 'PYTHONDONTWRITEBYTECODE': '1'}
TARGETS = (     # (name, numerator figure x factor, denominator figure, target, aim)
    ('one run: reference / simulate.py', ('reference: one 40 s run', 1),
     'one 40 s output-feedback run', 5.0, 10.0),
    ('100 seeds: 100 x reference / simulate.py --seeds 100', ('reference: one 40 s run', 100),
     '100 seeds x 40 s, batched', 25.0, None),
)
BATCH_SIZES = (1, 10, 100)

TARGET_MODE = 'output_feedback'
WARMUP_S = 5.0
TICK = f'whole tick ({TARGET_MODE}, ClosedLoop.tick)'
LOGGING = 'logging (record_tick)'
W = 56                       # name column width


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated seconds of each whole run (default 40)')
    parser.add_argument('--scenario', default='circle')
    parser.add_argument('--gains', default='paper', help='gain profile (default paper)')
    parser.add_argument('--repeat', type=int, default=3, metavar='N',
                        help='whole runs per law, best one counts (default 3)')
    parser.add_argument('--number', type=int, default=2000, metavar='N',
                        help='calls per timeit measurement of a component (default 2000)')
    parser.add_argument('--laws', nargs='+', choices=MODES, default=list(MODES))
    parser.add_argument('--batch-duration', type=float, default=2.0, metavar='S',
                        help='simulated seconds of each per-tick batch measurement (default 2)')
    parser.add_argument('--only-table', action='store_true',
                        help='only the targets, the batch scaling and the tick parts')
    parser.add_argument('--baseline', type=Path, metavar='DIR',
                        help='another checkout (with its .venv) whose simulate.py is timed '
                             'alongside')
    parser.add_argument('--json', type=Path, metavar='PATH', help='write the results here')
    BenchmarkRecord.add_argument(parser, 'offline')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    return parser.parse_args(argv)


def time_process(script: Path, args: list[str], repeat: int, env: dict | None = None
                 ) -> tuple[list[float], list[float]]:
    """Wall and CPU (user + system) seconds of whole processes, start-up and exit
    included.  On a shared machine the CPU time is the steadier figure."""
    import resource
    # the script's own checkout's interpreter: a --baseline run with this one's would
    # import this checkout's packages (they are installed editable into its .venv)
    own = script.parents[1] / '.venv' / 'bin' / 'python'
    python = str(own) if own.exists() else sys.executable
    walls, cpus = [], []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        quiet = ['--quiet'] if script.name == 'simulate.py' else []
        subprocess.run([python, str(script), *quiet, *args], check=True,
                       stdout=subprocess.DEVNULL, env=CACHE_ENV if env is None else env)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return walls, cpus


def process_table(repeat: int, baseline: Path | None) -> list[dict]:
    """The whole-process rows (best wall, and the CPU seconds of that process), this
    checkout's and, with ``baseline``, that checkout's simulate.py alongside; the rows
    alternate between the two so a change of load hits both."""
    rows = []
    folders = [SCRIPTS, BENCH] + ([] if baseline is None else [baseline / 'scripts'])
    for folder in folders:                        # warm the bytecode caches, untimed
        for script in ('simulate.py', 'paper_reference.py'):
            if (folder / script).exists():
                time_process(folder / script, ['--duration', '0.002'], 1)
    print(f'  {"figure (whole process)":<48} {"checkout":<9} {"best wall s":>11} '
          f'{"its CPU s":>9} {"load":>5}')
    for name, script, args, times in PROCESSES:
        checkouts = [('this', SCRIPTS if script == 'simulate.py' else BENCH)]
        if baseline is not None and script == 'simulate.py':
            checkouts.append(('baseline', baseline / 'scripts'))
        for label, folder in checkouts:
            env = NO_CACHE_ENV if NO_CACHE in name else None
            walls, cpus = time_process(folder / script, args, times or repeat, env)
            i = walls.index(min(walls))
            load = os.getloadavg()[0]
            rows.append({'figure': name, 'checkout': label, 'script': script, 'args': args,
                         'wall_s_best': walls[i], 'cpu_s': cpus[i], 'wall_s_all': walls,
                         'cpu_s_all': cpus, 'load_average_1min': round(load, 2)})
            print(f'  {name:<48} {label:<9} {walls[i]:>11.2f} {cpus[i]:>9.2f} {load:>5.1f}',
                  flush=True)
    return rows


def _verdict(ratio: float, target: float, aim: float | None) -> str:
    return ('aim met' if aim is not None and ratio >= aim else
            'target met' if ratio >= target else 'NOT met')


def target_ratios(rows: list[dict]) -> list[dict]:
    """The issue's ratios from the rows of this checkout (wall and CPU; on a loaded
    machine the wall ratio also measures the scheduler, the CPU ratio less so)."""
    mine = {r['figure']: r for r in rows if r['checkout'] == 'this'}
    out = []
    for name, (numerator, factor), denominator, target, aim in TARGETS:
        top, bottom = mine[numerator], mine[denominator]
        wall = factor * top['wall_s_best'] / bottom['wall_s_best']
        cpu = factor * top['cpu_s'] / bottom['cpu_s']
        out.append({'ratio': name, 'wall': wall, 'cpu': cpu, 'target': target, 'aim': aim,
                    'verdict_wall': _verdict(wall, target, aim),
                    'verdict_cpu': _verdict(cpu, target, aim)})
        print(f'  {name:<54} {wall:>6.1f}x wall, {cpu:>6.1f}x CPU  (target {target:g}x'
              f'{"" if aim is None else f", aim {aim:g}x"}): wall {out[-1]["verdict_wall"]}, '
              f'CPU {out[-1]["verdict_cpu"]}')
    return out


def reference_agreement(duration_s: float = 2.0) -> dict:
    """Max |reference - engine| over a short run, per logged signal."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'reference.npz'
        subprocess.run([sys.executable, str(REFERENCE), '--duration', str(duration_s),
                        '--out', str(out)], check=True, stdout=subprocess.DEVNULL)
        ref = dict(np.load(out))
    traj, _ = ClosedLoop(make_config(TARGET_MODE, 'circle', duration_s, 'paper')).run()
    diff = {name: float(np.max(np.abs(ref[name] - getattr(traj, name))))
            for name in ('position_rad', 'velocity_radps', 'torque_nm')}
    print(f'  reference vs engine over {duration_s:g} s, max |difference|: '
          + ', '.join(f'{k} {v:.1e}' for k, v in diff.items()))
    return {'duration_s': duration_s, 'max_abs_difference': diff}


def batch_scaling(duration_s: float) -> list[dict]:
    """us per tick of the batched engine at each B (output feedback, circle)."""
    cfg = make_config(TARGET_MODE, 'circle', duration_s, 'paper')
    rows = []
    print(f'  {"B":>5} {"us/tick (batch)":>16} {"us per run-tick":>16} {"CPU us/tick":>12} '
          f'{"load":>5}')
    for size in BATCH_SIZES:
        batch = BatchLoop(seed_configs(cfg, range(size)))
        cpu = time.process_time()
        batch.run()
        cpu_us = 1e6 * (time.process_time() - cpu) / cfg.ticks
        us = 1e6 * batch.wall_time_s / cfg.ticks
        load = os.getloadavg()[0]
        rows.append({'batch': size, 'us_per_tick': us, 'us_per_run_tick': us / size,
                     'cpu_us_per_tick': cpu_us, 'load_average_1min': round(load, 2)})
        print(f'  {size:>5} {us:>16.1f} {us / size:>16.1f} {cpu_us:>12.1f} {load:>5.1f}',
              flush=True)
    return rows


def make_config(mode: str, scenario: str, duration_s: float, gains: str) -> StackConfig:
    settle_s = min(5.0, duration_s / 2.0)
    return load_config(overrides={'/**': {'run': {
        'mode': mode, 'scenario': scenario, 'duration_s': duration_s, 'settle_s': settle_s,
        'gains': gains, 'latency_ms': 0.0}}})


def time_whole_runs(cfg: StackConfig, repeat: int) -> dict:
    walls = []
    for _ in range(repeat):
        loop = ClosedLoop(cfg)
        _, summary = loop.run()
        walls.append(summary['wall_time_s'])
    best = min(walls)
    return {'ticks': cfg.ticks, 'simulated_s': cfg.ticks * cfg.dt_s, 'wall_s_best': best,
            'wall_s_all': walls, 'steps_per_s': cfg.ticks / best,
            'real_time_factor': cfg.ticks * cfg.dt_s / best,
            'us_per_tick': 1e6 * best / cfg.ticks}


def warmed_loop(cfg: StackConfig) -> ClosedLoop:
    """A loop run for WARMUP_S, so the state, observer and weights are representative."""
    loop = ClosedLoop(cfg)
    for _ in range(int(round(WARMUP_S / cfg.dt_s))):
        loop.tick()
    return loop


def best_us_per_call(make_call: Callable[[], Callable[[], object]], number: int,
                     repeat: int = 5) -> float:
    """Best of ``repeat`` timeit runs; each starts from a fresh copy of the warm state."""
    best = math.inf
    for _ in range(repeat):
        call = make_call()
        best = min(best, timeit.timeit(call, number=number) / number)
    return best * 1e6


def component_costs(scenario: str, gains: str, laws: list[str], number: int
                    ) -> dict[str, float]:
    costs: dict[str, float] = {}
    # The output-feedback loop has every component, the observer included.
    of_cfg = make_config(TARGET_MODE, scenario, 2 * WARMUP_S, gains)
    base = warmed_loop(of_cfg)
    m = base.plant.sample()
    velocity = observe(base.observer, m)
    t_s = m.t_s
    ref = base.reference.sample(t_s)
    result = control(base.controller, base.safety, t_s, ref, m.position_rad, velocity, None,
                     of_cfg.dt_s)
    base.plant.step(base.delay.segments(result.torque_nm))   # leave the plant between ticks
    pieces = [(of_cfg.dt_s, result.torque_nm)]

    def plant_call():
        plant = copy.deepcopy(base.plant)

        def call():
            plant.sample()
            plant.step(pieces)
        return call

    def observer_call():
        observer = copy.deepcopy(base.observer)
        position = m.position_rad
        return lambda: observer.update(position)

    def tick_call():
        loop = copy.deepcopy(base)
        return loop.tick

    traj = Trajectory.empty(1)
    record = base.tick()

    reference = base.reference
    costs['plant (sample + step)'] = best_us_per_call(plant_call, number)
    costs['observer update'] = best_us_per_call(observer_call, number)
    costs['reference sample'] = best_us_per_call(lambda: (lambda: reference.sample(t_s)),
                                                 number)
    def safety_call():
        safety = copy.deepcopy(base.safety)
        return lambda: safety.check_state(m.position_rad, velocity)

    def delay_call():
        delay = copy.deepcopy(base.delay)
        return lambda: delay.segments(result.torque_nm)

    costs['safety check'] = best_us_per_call(safety_call, number)
    costs['actuation delay (segments)'] = best_us_per_call(delay_call, number)
    for mode in laws:
        cfg = make_config(mode, scenario, 2 * WARMUP_S, gains)
        loop = warmed_loop(cfg)
        mm = loop.plant.sample()
        vel = observe(loop.observer, mm)
        force = mm.force_n if loop.uses_force else None
        r = loop.reference.sample(mm.t_s)

        def controller_call(loop=loop, mm=mm, vel=vel, force=force, r=r, dt=cfg.dt_s):
            controller = copy.deepcopy(loop.controller)
            return lambda: controller.step(mm.t_s, mm.position_rad, vel, r, force, dt)
        costs[f'control law ({mode})'] = best_us_per_call(controller_call, number)
    costs[TICK] = best_us_per_call(tick_call, number)
    costs[LOGGING] = best_us_per_call(lambda: (lambda: record_tick(traj, 0, record)), number)
    return costs


def values_parts(number: int) -> dict[str, float]:
    """us per call of each part of the single run's tick (ClosedLoop.tick: the functions
    the nodes call), output feedback warmed for 2 s, timeit best of 7.  The plant's RK4
    step is timed on a fixed state (a plant stepped 10^5 times with one torque would drift
    into its end stops)."""
    cfg = make_config(TARGET_MODE, 'circle', 2.0, 'paper')
    loop = ClosedLoop(cfg)
    loop.run()
    plant, observer, law = loop.plant, loop.observer, loop.controller.law
    ref = ReferenceSample(*loop.reference.sample_values(1.0))
    state = plant.state_values
    arm = plant.arm(0.0)
    q, v = state[:2], state[2:]
    z = (*q, *v, 0.1, 0.2, 0.3, 0.4)
    parts = {
        'user force and position (SimulatedPlant.sample_values)': plant.sample_values,
        'reference (Reference.sample_values)': lambda: loop.reference.sample_values(1.0),
        'observer (update_values)': lambda: observer.update_values(q[0], q[1]),
        'safety (check_state)': lambda: loop.safety.check_state(q, v, 1.0),
        'law (update)': lambda: law.update(1.0, q, v, ref, None, cfg.dt_s),
        '  of it the RBF basis (RBFNetwork.basis_values)': lambda: law.network.basis_values(z),
        'step 3 (control: safety, law, limit)': lambda: control(
            loop.controller, loop.safety, 1.0, ref, q, v, None, cfg.dt_s),
        'delay (segments_values)': lambda: loop.delay.segments_values(0.1, 0.2),
        'plant RK4 step (rk4_step)': lambda: arm.rk4_step(state, cfg.dt_s, 1.0, 2.0, 0.1, 0.2),
    }
    costs = {name: min(timeit.repeat(call, number=number, repeat=7)) / number * 1e6
             for name, call in parts.items()}
    long = make_config(TARGET_MODE, 'circle', 10.0, 'paper')
    best = math.inf
    for _ in range(3):
        run = ClosedLoop(long)
        cpu = time.process_time()
        run.run()
        best = min(best, (time.process_time() - cpu) / long.ticks * 1e6)
    costs['whole tick in ClosedLoop.run (CPU, 10 s run, best of 3)'] = best
    print(f'  {"single run, part of the tick (one call)":<{W}} {"us":>7}   load '
          f'{os.getloadavg()[0]:.1f}')
    for name, us in costs.items():
        print(f'  {name:<{W}} {us:>7.2f}')
    return costs


def environment() -> dict:
    try:
        load = os.getloadavg()
    except OSError:
        load = (math.nan,) * 3
    return {'python': platform.python_version(), 'numpy': np.__version__,
            'machine': platform.machine(), 'cpu_count': os.cpu_count(),
            'PYTHONDONTWRITEBYTECODE (inherited)': os.environ.get('PYTHONDONTWRITEBYTECODE'),
            'load_average_1_5_15': [round(v, 2) for v in load],
            'OPENBLAS_CORETYPE': os.environ.get('OPENBLAS_CORETYPE')}


def record_markdown(env: dict, table: list[dict], ratios: list[dict], agreement: dict,
                    scaling: list[dict], parts: dict, runs: dict) -> str:
    """The body of docs/benchmarks/offline.md."""
    lines = ['Measured by `bench/benchmark_offline.py`: whole processes, start-up and exit',
             'included; best wall time of the repeats and the CPU seconds of that process.',
             f'Python {env["python"]}, numpy {env["numpy"]}.  The processes run with '
             'compiled modules cached (Python\'s default; the environment set',
             f'PYTHONDONTWRITEBYTECODE={env["PYTHONDONTWRITEBYTECODE (inherited)"]}, so the '
             'rows "no bytecode cache" show that case too).', '',
             '## Targets (issue 17)', '',
             '| ratio | wall | CPU | target | aim | verdict (wall) | verdict (CPU) |',
             '|---|---|---|---|---|---|---|']
    for r in ratios:
        aim = '-' if r['aim'] is None else f'{r["aim"]:g}x'
        lines.append(f'| {r["ratio"]} | {r["wall"]:.1f}x | {r["cpu"]:.1f}x | '
                     f'{r["target"]:g}x | {aim} | {r["verdict_wall"]} | {r["verdict_cpu"]} |')
    load = env['load_average_1_5_15'][0]
    lines += ['', f'The machine was {"quiet" if load < 1.0 else "not quiet"}: load average '
              f'{load} (1 min) at the start on {env["cpu_count"]} cores, other engineers\' '
              'processes running; the CPU ratio is the steadier figure then.']
    diff = agreement['max_abs_difference']
    lines += ['', 'The reference is `bench/paper_reference.py`, the paper\'s equations with '
              'numpy matrices (independent of `src/`\'s arithmetic); over '
              f'{agreement["duration_s"]:g} s its trajectory differs from the engine\'s by at '
              'most ' + ', '.join(f'{v:.1e} ({k})' for k, v in diff.items()) + '.', '',
              '## Whole processes', '',
              '| figure | checkout | best wall s | its CPU s | load (1 min) |',
              '|---|---|---|---|---|']
    for r in table:
        lines.append(f'| {r["figure"].strip()} | {r["checkout"]} | {r["wall_s_best"]:.2f} | '
                     f'{r["cpu_s"]:.2f} | {r["load_average_1min"]} |')
    lines += ['', '## Batched engine per tick (output feedback, circle)', '',
              '| B | us/tick | us per run-tick | CPU us/tick | load |', '|---|---|---|---|---|']
    for r in scaling:
        lines.append(f'| {r["batch"]} | {r["us_per_tick"]:.1f} | {r["us_per_run_tick"]:.1f} | '
                     f'{r["cpu_us_per_tick"]:.1f} | {r["load_average_1min"]} |')
    lines += ['', '## Parts of the single run\'s tick', '', '| part | us |', '|---|---|']
    lines += [f'| {name.strip()} | {us:.2f} |' for name, us in parts.items()]
    if runs:
        lines += ['', '## Each law, 40 s loop (ClosedLoop.run, in process)', '',
                  '| law | best wall s | x real time | us/tick |', '|---|---|---|---|']
        lines += [f'| {mode} | {r["wall_s_best"]:.3f} | {r["real_time_factor"]:.1f} | '
                  f'{r["us_per_tick"]:.1f} |' for mode, r in runs.items()]
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    args = parse_args(argv)
    record = BenchmarkRecord('offline', 'Offline engine speed')
    env = environment()
    print(f'offline benchmark: {args.scenario}, {args.duration:g} s simulated, gains '
          f'{args.gains}, best of {args.repeat}')
    print(f'  python {env["python"]}, numpy {env["numpy"]}, {env["machine"]}, '
          f'{env["cpu_count"]} cpus, load average {env["load_average_1_5_15"]}, '
          f'OPENBLAS_CORETYPE={env["OPENBLAS_CORETYPE"]}')
    print()
    table = process_table(args.repeat, args.baseline)
    print()
    ratios = target_ratios(table)
    agreement = reference_agreement()
    print()
    scaling = batch_scaling(args.batch_duration)
    print()
    parts = values_parts(args.number)
    runs: dict = {}
    result = {'environment': env, 'processes': table, 'targets': ratios,
              'reference_agreement': agreement, 'batch_scaling': scaling,
              'single_run_parts_us': parts}
    if not args.only_table:
        cfgs = {mode: make_config(mode, args.scenario, args.duration, args.gains)
                for mode in args.laws}
        print()
        print(f'  {"law":<16} {"best wall s":>11} {"steps/s":>9} {"x real time":>11} '
              f'{"us/tick":>8}')
        for mode, cfg in cfgs.items():
            r = runs[mode] = time_whole_runs(cfg, args.repeat)
            print(f'  {mode:<16} {r["wall_s_best"]:>11.3f} {r["steps_per_s"]:>9.0f} '
                  f'{r["real_time_factor"]:>11.1f} {r["us_per_tick"]:>8.1f}', flush=True)
        costs = component_costs(args.scenario, args.gains, args.laws, args.number)
        print()
        print(f'  {"component (one call, timeit best of 5)":<{W}} {"us":>7}')
        for name, us in costs.items():
            print(f'  {name:<{W}} {us:>7.1f}')
        result.update(runs=runs, component_us_per_tick=costs)
    record.publish(record_markdown(env, table, ratios, agreement, scaling, parts, runs),
                   args.write_docs)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
