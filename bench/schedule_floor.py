#!/usr/bin/env python3
"""How late this machine wakes a real-time thread: the robot side's 1 kHz schedule alone.

The same ``WallSchedule`` the robot side sleeps on (rehab_robot.wall_schedule), at the
plant's real-time priority (SCHED_FIFO, memory locked, as bringup starts it on the wall
clock), with no graph and no ROS.  A deadline miss is a wake-up more than 0.5 ms late,
as in the graph's figures.  What it misses, no graph on this machine can miss less:
bench/benchmark_mujoco.py prints it next to the graph's misses.

    .venv/bin/python bench/schedule_floor.py --duration 10
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import sys
from pathlib import Path

from rehab_bringup.nodes import RT_PRIORITY
from rehab_node_base.realtime import RealtimeOptions, apply_realtime
from rehab_robot.wall_schedule import WallSchedule


def kernel_preemption() -> str:
    """The kernel's preemption model: a task woken on time can wait for another's system
    call to finish under ``none``; ``full`` (or PREEMPT_RT) preempts it."""
    try:
        for word in Path('/proc/cmdline').read_text().split():
            if word.startswith('preempt='):
                return word.split('=', 1)[1] + ' (boot parameter)'
        model = Path('/sys/kernel/debug/sched/preempt').read_text().split()
        chosen = [m.strip('()') for m in model if m.startswith('(')]
        if chosen:
            return chosen[0]
    except OSError:
        pass
    version = os.uname().version
    return next((m for m in ('PREEMPT_RT', 'PREEMPT_DYNAMIC', 'PREEMPT') if m in version),
                'unknown')


def run_floor(duration_s: float, priority: int) -> dict:
    """Sleep to every 1 ms deadline for ``duration_s``; the lateness figures [us]."""
    # the nodes' own settings code, as bringup's plant gets them on the wall clock
    done = apply_realtime(RealtimeOptions(priority=priority, lock_memory=True),
                          lambda message: print(f'schedule_floor: {message}', file=sys.stderr))
    realtime = done.get('rt_priority', False)   # False: the floor is the normal scheduler's
    ticks = int(round(duration_s * 1000))
    schedule = WallSchedule(1_000_000, ticks)
    schedule.start()
    late_ns = []
    tick = 1
    while tick <= ticks:
        wake = schedule.wait_for(tick)
        late_ns.append(wake.late_ns)
        tick = wake.slot + 1
    late_ns.sort()

    def pct(q: float) -> float:
        return late_ns[min(len(late_ns) - 1, int(q * len(late_ns)))] * 1e-3
    return {'ticks': ticks, 'deadline_misses': schedule.deadline_misses,
            'ticks_skipped': schedule.ticks_skipped, 'realtime': realtime,
            'priority': priority if realtime else 0,
            'late_p50_us': pct(0.5), 'late_p99_us': pct(0.99), 'late_p999_us': pct(0.999),
            'late_max_us': late_ns[-1] * 1e-3, 'kernel_preemption': kernel_preemption()}


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(prog='schedule_floor.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=10.0, metavar='S')
    parser.add_argument('--priority', type=int, default=RT_PRIORITY['plant'],
                        help='SCHED_FIFO priority (default: the plant\'s)')
    parser.add_argument('--json', action='store_true', help='print the figures as JSON')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    figures = run_floor(args.duration, args.priority)
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"{figures['ticks']} ticks at SCHED_FIFO {figures['priority']} "
              f"(kernel preemption: {figures['kernel_preemption']}): "
              f"{figures['deadline_misses']} deadline misses, late p50 "
              f"{figures['late_p50_us']:.0f} us, p99 {figures['late_p99_us']:.0f} us, "
              f"p99.9 {figures['late_p999_us']:.0f} us, max {figures['late_max_us']:.0f} us")
    return 0


if __name__ == '__main__':
    sys.exit(main())
