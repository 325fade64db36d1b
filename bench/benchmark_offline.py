#!/usr/bin/env python3
"""Speed of the offline closed loop: whole processes, the batch, whole runs per law, tick parts.

First the issue-12 table, measured as whole processes (start-up, imports, summary and
exit included): one 40 s output-feedback run (`simulate.py`, best of --repeat) and 100
seeds x 40 s as one batch (`simulate.py --seeds 100`), against their targets; then the
batched engine's cost per tick at B = 1, 10 and 100 (rehab_closed_loop.batch, a
--batch-duration run each, so the scaling shows).

For each law the 40 s offline loop (ClosedLoop.run, as scripts/simulate.py runs it) is
timed best of 3, giving steps/s and the real-time factor.  Then, on a representative
state (the loop warmed up for 5 s of the circle), timeit measures one tick's pieces:
the plant (sample + step), the observer update, the control law (Controller.step) and
the reference.  Nothing is asserted; the target (the 40 s output-feedback run in <= 2 s
of wall time, i.e. >= 20x real time) is reported as met or not met.

    .venv/bin/python bench/benchmark_offline.py [--json results/benchmark.json]

Timings depend on what else runs on the machine; the load average is printed with them.
OPENBLAS_CORETYPE is only reported, never changed.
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

from rehab_analysis.summary import Trajectory
from rehab_closed_loop.batch import BatchLoop, seed_configs
from rehab_closed_loop.loop import ClosedLoop, control, observe, record_tick
from rehab_config.schema import MODES, StackConfig, load_config

SIMULATE = Path(__file__).resolve().parent / 'simulate.py'
PROCESS_TARGETS = (   # (figure, simulate.py arguments, target s, aim s)
    ('one 40 s output-feedback run', ['--duration', '40'], 1.0, 0.4),
    ('  its start-up and exit alone', ['--duration', '0.001'], math.nan, math.nan),
    ('100 seeds x 40 s, batched', ['--duration', '40', '--seeds', '100'], 20.0, 5.0),
    ('  the same, --workers 2', ['--duration', '40', '--seeds', '100', '--workers', '2'],
     20.0, 5.0),
)
BATCH_SIZES = (1, 10, 100)

TARGET_MODE = 'output_feedback'
TARGET_WALL_S = 2.0          # for TARGET_DURATION_S of simulated time
TARGET_DURATION_S = 40.0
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
                        help='only the whole-process table and the batch scaling')
    parser.add_argument('--json', type=Path, metavar='PATH', help='write the results here')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    return parser.parse_args(argv)


def time_process(args: list[str], repeat: int) -> tuple[list[float], list[float]]:
    """Wall and CPU (user + system) seconds of whole `simulate.py` processes, start-up
    and exit included.  On a shared machine the CPU time is the steadier figure."""
    import resource
    walls, cpus = [], []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run([sys.executable, str(SIMULATE), '--quiet', *args], check=True,
                       stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return walls, cpus


def _verdict(seconds: float, target: float, aim: float) -> str:
    if math.isnan(target):
        return '-'                          # a part of a figure, no target of its own
    return 'aim met' if seconds <= aim else 'target met' if seconds <= target else 'NOT met'


def process_table(repeat: int) -> list[dict]:
    """The whole-process rows.  The verdict is given on the best wall time and on the
    CPU (user + system) seconds of the same process: on this shared 2-core machine the
    CPU figure is the load-robust one, the wall figure holds only at a load below ~1
    (the 1-minute load average is printed with each row)."""
    rows = []
    print(f'  {"figure (whole process)":<34} {"best wall s":>11} {"its CPU s":>9} '
          f'{"target s":>9} {"aim s":>6} {"load":>5}  verdict: wall / CPU')
    for name, args, target, aim in PROCESS_TARGETS:
        walls, cpus = time_process(args, repeat if '--seeds' not in args else 1)
        load = os.getloadavg()[0]
        i = walls.index(min(walls))
        best = walls[i]
        by_wall, by_cpu = _verdict(best, target, aim), _verdict(cpus[i], target, aim)
        if '--workers' in args:     # two processes: CPU seconds add up, wall is the figure
            by_cpu = 'n/a'
        rows.append({'figure': name, 'args': args, 'wall_s_best': best, 'wall_s_all': walls,
                     'cpu_s_all': cpus, 'target_s': target, 'aim_s': aim,
                     'load_average_1min': round(load, 2),
                     'verdict': by_wall, 'verdict_cpu': by_cpu})
        goals = (f'{"-":>9} {"-":>6}' if math.isnan(target)
                 else f'{target:>9.1f} {aim:>6.1f}')
        print(f'  {name:<34} {best:>11.2f} {cpus[i]:>9.2f} {goals} '
              f'{load:>5.1f}  {by_wall} / {by_cpu}', flush=True)
    return rows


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
    """us per call of each part of the single run's tick (ClosedLoop._run_values: the
    components' *_values methods), output feedback warmed for 2 s, timeit best of 7.  The
    plant's RK4 step is timed on a fixed state (a plant stepped 10^5 times with one torque
    would drift into its end stops)."""
    from rehab_controller.controller import control_values
    cfg = make_config(TARGET_MODE, 'circle', 2.0, 'paper')
    loop = ClosedLoop(cfg)
    loop.run()
    plant, observer, law = loop.plant, loop.observer, loop.controller.law
    ref = loop.reference.sample_values(1.0)
    state = plant.state_values
    arm = plant.arm(0.0)
    q, v = state[:2], state[2:]
    z = (*q, *v, 0.1, 0.2, 0.3, 0.4)
    parts = {
        'user force (UserForce.sample_values)': lambda: plant._force.sample_values(1.0),
        'reference (Reference.sample_values)': lambda: loop.reference.sample_values(1.0),
        'observer (update_values)': lambda: observer.update_values(q[0], q[1]),
        'safety (check_state)': lambda: loop.safety.check_state(q, v, 1.0),
        'law (update_values)': lambda: law.update_values(q, v, ref, cfg.dt_s),
        '  of it the RBF basis (basis_in_place)': lambda: law.network.basis_in_place(z),
        'step 3 (control_values: safety, law, limit)': lambda: control_values(
            loop.controller, loop.safety, 1.0, ref, q, v, cfg.dt_s),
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
            'load_average_1_5_15': [round(v, 2) for v in load],
            'OPENBLAS_CORETYPE': os.environ.get('OPENBLAS_CORETYPE')}


def main(argv=None) -> int:
    args = parse_args(argv)
    env = environment()
    print(f'offline benchmark: {args.scenario}, {args.duration:g} s simulated, gains '
          f'{args.gains}, best of {args.repeat}')
    print(f'  python {env["python"]}, numpy {env["numpy"]}, {env["machine"]}, '
          f'{env["cpu_count"]} cpus, load average {env["load_average_1_5_15"]}, '
          f'OPENBLAS_CORETYPE={env["OPENBLAS_CORETYPE"]}')
    print()
    table = process_table(args.repeat)
    print()
    scaling = batch_scaling(args.batch_duration)
    print()
    parts = values_parts(args.number)
    if args.only_table:
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({'environment': env, 'processes': table,
                                             'batch_scaling': scaling,
                                             'single_run_parts_us': parts},
                                            indent=2) + '\n')
        return 0
    cfgs = {mode: make_config(mode, args.scenario, args.duration, args.gains)
            for mode in args.laws}
    runs = {}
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
    parts = sum(costs[k] for k in ('plant (sample + step)', 'observer update',
                                   'reference sample', 'safety check',
                                   'actuation delay (segments)', f'control law ({TARGET_MODE})'))
    glue = costs[TICK] - parts
    print(f'  {"  tick minus its parts above":<{W}} {glue:>7.1f}   (tuples, arrays, calls)')
    if TARGET_MODE in runs:
        rest = runs[TARGET_MODE]['us_per_tick'] - costs[TICK] - costs[LOGGING]
        print(f'  {"whole run per tick - tick - logging":<{W}} {rest:>7.1f}'
              '   (run loop, caches, other processes)')

    target = None
    if TARGET_MODE in runs:
        r = runs[TARGET_MODE]
        wall_40 = r['wall_s_best'] * TARGET_DURATION_S / r['simulated_s']
        met = wall_40 <= TARGET_WALL_S
        target = {'mode': TARGET_MODE, 'scenario': args.scenario,
                  'wall_s_for_40_s': wall_40, 'limit_s': TARGET_WALL_S, 'met': met}
        scaled = '' if r['simulated_s'] == TARGET_DURATION_S else ' (scaled to 40 s)'
        print()
        print(f'target: {TARGET_MODE} 40 s in <= {TARGET_WALL_S:g} s wall (>= 20x real '
              f'time): {wall_40:.2f} s{scaled}, {r["real_time_factor"]:.1f}x -> '
              f'target {"met" if met else "not met"}')
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            'scenario': args.scenario, 'duration_s': args.duration, 'gains': args.gains,
            'repeat': args.repeat, 'environment': env, 'processes': table,
            'batch_scaling': scaling, 'single_run_parts_us': parts, 'runs': runs,
            'component_us_per_tick': costs, 'target': target}, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
