#!/usr/bin/env python3
"""Speed of the MuJoCo plant: CPU per tick, lockstep real-time factor, wall-clock period.

1. CPU per tick of the robot side over the MuJoCo backend (rehab_robot.robot_run, no
   ROS): sample the sensors, take a command (clamp, stamp match, own limits, watchdog,
   e-stop check) and step MuJoCo 1 ms; and of MuJoCo's mj_step alone.  Target: <= 100 us per tick.
2. The graph in separate processes, lockstep, output feedback: real-time factor with
   --plant mujoco against --plant sim (alternating rounds).  Target: >= 1.0.
3. The same on the wall clock: period p50 / p99 / max and deadline misses of the driver
   against the simulated plant's, and against the schedule alone (bench/schedule_floor.py:
   the robot side's sleep at its priority with no graph, what this machine allows).

With --write-docs writes docs/benchmarks/mujoco.md (rehab_analysis.bench_record):

    .venv/bin/python bench/benchmark_mujoco.py --rounds 2 --duration 10
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from rehab_analysis.bench_record import BenchmarkRecord
from rehab_config.schema import load_config
from rehab_hardware.interface import load_backend
from rehab_robot.robot_run import RobotRun

ROOT = Path(__file__).resolve().parents[1]


def cpu_per_tick_us(effects: str, ticks: int) -> tuple[float, float]:
    """(driver tick, mj_step alone) CPU [us per tick], median of 5 blocks of ``ticks``."""
    # No user force: with it, the constant gravity hold below let the arm drift into a
    # limit after 0.4 s, and the blocks timed the robot side's stop instead of a tick
    # (this record until 2026-12-24: 143 us "per tick", 90 % of the ticks stopping).
    quiet_user = {'bias_n': [0.0, 0.0], 'sin_amplitude_n': [0.0, 0.0],
                  'cos_amplitude_n': [0.0, 0.0], 'noise_std_n': 0.0}
    cfg = load_config(overrides={'/**': {'run': {'duration_s': 5 * ticks / 1000 + 1.0,
                                                 'settle_s': 0.0}},
                                 'plant': {'mujoco': {'effects': effects},
                                           'user_force': quiet_user}})
    run = RobotRun(cfg, 'sim', load_backend('mujoco'))
    plant = run.backend.plant
    hold = run.guard.stop._gravity(plant.position_rad)   # keeps the arm near rest
    blocks = []
    for _ in range(5):
        start = time.process_time()
        for _ in range(ticks):
            stamp, *_ = run.next_sample()
            run.take_command(hold, stamp, 0)
        blocks.append((time.process_time() - start) / ticks * 1e6)
    if run.guard.stop.engaged:
        raise RuntimeError('the robot side stopped during the CPU blocks: they timed its '
                           'stop, not a tick')
    model, data = plant.model, plant.data
    steps = []
    for _ in range(5):
        start = time.process_time()
        for _ in range(ticks):
            mujoco.mj_step(model, data)
        steps.append((time.process_time() - start) / ticks * 1e6)
    return statistics.median(blocks), statistics.median(steps)


def graph_run(plant: str, clock: str, duration_s: float, domain_id: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        summary_path = Path(tmp) / 'summary.json'
        cmd = [sys.executable, str(ROOT / 'scripts/bringup.py'), '--plant', plant,
               '--mode', 'output_feedback', '--clock', clock, '--duration', str(duration_s),
               '--quiet', '--domain-id', str(domain_id), '--summary-json', str(summary_path)]
        result = subprocess.run(cmd, capture_output=True, text=True,
                                timeout=120 + 10 * duration_s)
        if not summary_path.exists():
            raise RuntimeError(f'bringup {plant}/{clock} failed ({result.returncode}): '
                               f'{result.stderr[-1500:]}')
        summary = json.loads(summary_path.read_text())
        summary['exit_code'] = result.returncode
        return summary


def floor_run(duration_s: float) -> dict:
    """bench/schedule_floor.py in its own process (it takes SCHED_FIFO)."""
    result = subprocess.run([sys.executable, str(ROOT / 'bench/schedule_floor.py'),
                             '--duration', str(duration_s), '--json'],
                            capture_output=True, text=True, timeout=60 + 2 * duration_s)
    if result.returncode != 0:
        raise RuntimeError(f'schedule_floor.py failed: {result.stderr[-1500:]}')
    return json.loads(result.stdout.strip().splitlines()[-1])


def verdict(summary: dict) -> str:
    """The safety verdict, with the kinds of its events (e.g. a watchdog trip)."""
    kinds = sorted({e['kind'] for e in summary['safety'].get('events', [])})
    return summary['safety']['verdict'] + (f' ({", ".join(kinds)})' if kinds else '')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='benchmark_mujoco.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--duration', type=float, default=10.0, metavar='S')
    parser.add_argument('--ticks', type=int, default=2000, help='per CPU block')
    parser.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID',
                                                                           '57')))
    BenchmarkRecord.add_argument(parser, 'mujoco')
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    record = BenchmarkRecord('mujoco', 'MuJoCo plant: CPU per tick, lockstep RTF, wall period')
    lines = ['## 1. CPU per tick (no ROS)', '',
             f'the robot side (`RobotRun`) over the MuJoCo backend in lockstep, one command '
             f'per sample; median of 5 blocks of {args.ticks} ticks, '
             f'`time.process_time`. Target: <= 100 us.', '',
             '| effects | driver tick: sample + command checks + mj_step [us] '
             '| mj_step alone (RK4, 1 ms) [us] |', '|---|---|---|']
    for effects in ('ideal', 'realistic'):
        tick_us, step_us = cpu_per_tick_us(effects, args.ticks)
        lines.append(f'| {effects} | {tick_us:.1f} | {step_us:.1f} |')
        print(lines[-1], flush=True)
    figures: dict[tuple[str, str], list[dict]] = {}
    floors: list[dict] = []
    for _ in range(args.rounds):
        for clock in ('sim', 'wall'):
            for plant in ('sim', 'mujoco'):
                s = graph_run(plant, clock, args.duration, args.domain_id)
                figures.setdefault((plant, clock), []).append(s)
                print(f'{plant}/{clock}: rtf {s["real_time_factor"]:.3f} period '
                      f'{s["timing"]["period_ms"]} exit {s["exit_code"]}', flush=True)
        floors.append(floor_run(args.duration))
        print(f'schedule alone: {floors[-1]}', flush=True)
    lines += ['', '## 2. Lockstep, separate processes (output feedback)', '',
              f'`bringup.py --plant P --clock sim --duration {args.duration:g}`, '
              f'{args.rounds} alternating rounds (real-time factor of each). Target: >= 1.0.',
              '', '| plant | real-time factor per round | median | safety verdicts |',
              '|---|---|---|---|']
    for plant in ('sim', 'mujoco'):
        runs = figures[(plant, 'sim')]
        rtf = [s['real_time_factor'] for s in runs]
        lines.append(f'| {plant} | {", ".join(f"{x:.2f}" for x in rtf)} | '
                     f'{statistics.median(rtf):.2f} | '
                     f'{", ".join(verdict(s) for s in runs)} |')
    lines += ['', '## 3. Wall clock (output feedback, deployment gains)', '',
              f'`bringup.py --plant P --clock wall --duration {args.duration:g}`: the '
              'driver\'s period (wake-up to wake-up) and deadline misses (a wake-up more '
              'than 0.5 ms late), per round.', '',
              '| plant | period p50 [ms] | p99 [ms] | max [ms] | deadline misses | '
              'stable | safety verdict |', '|---|---|---|---|---|---|---|']
    for plant in ('sim', 'mujoco'):
        for s in figures[(plant, 'wall')]:
            p = s['timing']['period_ms']
            lines.append(f'| {plant} | {p["p50"]:.3f} | {p["p99"]:.3f} | {p["max"]:.3f} | '
                         f'{s["timing"]["deadline_misses"]} | {s["stable"]} | '
                         f'{verdict(s)} |')
    lines += ['', f'The schedule alone (`bench/schedule_floor.py --duration '
              f'{args.duration:g}`, no graph, SCHED_FIFO {floors[0]["priority"]}, memory '
              f'locked; kernel preemption: {floors[0]["kernel_preemption"]}), one run per '
              'round: what this machine allows any driver.', '',
              '| run | deadline misses | late p50 [us] | p99 [us] | p99.9 [us] | max [us] |',
              '|---|---|---|---|---|---|']
    for i, f in enumerate(floors, 1):
        lines.append(f'| {i} | {f["deadline_misses"]} | {f["late_p50_us"]:.0f} | '
                     f'{f["late_p99_us"]:.0f} | {f["late_p999_us"]:.0f} | '
                     f'{f["late_max_us"]:.0f} |')
    lines += ['', 'The machine is shared by several engineers (2 cores); the load average '
              'above says how busy it was. Each figure is printed by this script; none is '
              'asserted by a test.']
    body = '\n'.join(lines)
    print(body)
    record.publish(body, args.write_docs)
    return 0


if __name__ == '__main__':
    sys.exit(main())
