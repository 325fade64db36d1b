#!/usr/bin/env python3
"""Cycle rates of the canopen backend against the emulated CiA 402 drives.

The backend (rehab_canopen.backend.CanopenArm) and the emulator process
(rehab_canopen.emulator) over python-can's udp_multicast, as a plain loop (no robot
side, no ROS): each tick ``read`` (SYNC, then both TPDO1s) and ``write`` (both RPDO1s).

1. Lockstep: ticks as fast as they go (time is the SYNC count); ticks per second and
   the SYNC -> TPDO reply time.
2. Wall clock, on an absolute schedule (tick k due at k dt, a late tick never shifts the
   next; slots passed over are skipped and counted), at 1 kHz and lower rates: the rate
   answered (ticks whose TPDO1s came within half a period, per second), the ticks
   missed (no TPDO1 in time), the late wake-ups (more than half a period), the skipped
   slots, and any drive fault (its sync monitor faults a drive at a SYNC 20 periods late).

A rate is *held* when at least 99 % of its ticks are answered (a miss holds the last
sample one tick; only ``plant.canopen.lost_tpdo_ticks`` misses in a row stop the arm), no
slot is skipped and no drive faults; ``plant.canopen.min_period_s`` should be the
shortest period held in every round.

    .venv/bin/python bench/benchmark_canopen.py                 # print
    .venv/bin/python bench/benchmark_canopen.py --record        # docs/benchmarks/canopen.md
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import select
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

from rehab_analysis.bench_record import BenchmarkRecord
from rehab_canopen.backend import CanopenArm
from rehab_config.schema import load_config
from rehab_hardware.interface import HardwareFault
from rehab_plant.dynamics import TwoLinkArm

HELD_FRACTION = 0.99


def bus_config(rate_hz: float, port: int, channel: str, duration_s: float):
    return load_config(overrides={
        '/**': {'loop': {'rate_hz': rate_hz},
                'run': {'duration_s': duration_s + 1.0, 'settle_s': 0.0}},
        # the measurement itself decides min_period_s: nothing refused here
        'plant': {'canopen': {'channel': channel, 'port': port, 'min_period_s': 1e-6}}})


@contextmanager
def emulator(channel: str, port: int, rt_priority: int):
    cmd = [sys.executable, '-m', 'rehab_canopen.emulator', '--channel', channel,
           '--port', str(port)]
    if rt_priority:
        cmd = ['chrt', '-f', str(rt_priority), *cmd]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 90)
        line = proc.stdout.readline() if ready else ''
        if not line.startswith('canopen emulator ready'):
            raise RuntimeError(f'emulator did not start: {line!r} (exit {proc.poll()})')
        yield proc
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def started(cfg, lockstep: bool) -> CanopenArm:
    arm = CanopenArm()
    arm.lockstep = lockstep
    arm.on_configure(cfg)
    arm.on_activate()
    return arm


def hold(cfg):
    """Gravity compensation and a soft pull to rest: the arm stays near its start."""
    gravity = TwoLinkArm(cfg.robot).gravity
    return lambda r: gravity(r.position_rad) - 5.0 * r.position_rad - r.velocity_radps


def lockstep_rate(cfg, ticks: int) -> dict:
    arm = started(cfg, lockstep=True)
    torque = hold(cfg)
    try:
        start = time.perf_counter()
        for k in range(ticks):
            arm.write(torque(arm.read(k * cfg.dt_s)))
        elapsed = time.perf_counter() - start
        rep = arm.report()['canopen']
    finally:
        arm.on_deactivate()
    return {'ticks': ticks, 'rate_hz': ticks / elapsed, 'reply_ms': rep['reply_ms'],
            'missing': sum(rep['tpdo_missing_ticks'])}


def wall_rate(cfg, duration_s: float) -> dict:
    arm = started(cfg, lockstep=False)
    torque = hold(cfg)
    dt_ns = int(round(cfg.dt_s * 1e9))
    ticks = int(round(duration_s / cfg.dt_s))
    late = skipped = done = 0
    fault = ''
    try:
        origin = time.monotonic_ns()
        slot = 0
        while slot < ticks:
            due = origin + slot * dt_ns
            now = time.monotonic_ns()
            if due > now:
                time.sleep((due - now) * 1e-9)
            wake = time.monotonic_ns()
            if wake - due > dt_ns // 2:
                late += 1
            now_slot = (wake - origin) // dt_ns
            if now_slot > slot:             # woke past later slots: those ticks are lost
                skipped += min(now_slot, ticks) - slot
                slot = now_slot
                if slot >= ticks:
                    break
            try:
                arm.write(torque(arm.read(slot * cfg.dt_s)))
            except HardwareFault as err:
                fault = f'tick {slot}: {err}'
                break
            done += 1
            slot += 1
        elapsed = (time.monotonic_ns() - origin) * 1e-9
        rep = arm.report()['canopen']
    finally:
        arm.on_deactivate()
    missing = sum(rep['tpdo_missing_ticks'])
    answered = max(0, done - max(rep['tpdo_missing_ticks']))
    return {'rate_hz': cfg.rate_hz, 'ticks': ticks, 'done': done, 'late': late,
            'skipped': skipped, 'missing': missing, 'answered': answered,
            'answered_hz': answered / elapsed, 'fault': fault, 'reply_ms': rep['reply_ms'],
            'held': (not fault and skipped == 0 and answered >= HELD_FRACTION * ticks)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='benchmark_canopen.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--rates', default='1000,500,250,100',
                        help='wall-clock rates to try [Hz] (default: %(default)s)')
    parser.add_argument('--duration', type=float, default=5.0, metavar='S',
                        help='per wall-clock rate (default: %(default)s)')
    parser.add_argument('--lockstep-ticks', type=int, default=3000)
    parser.add_argument('--rounds', type=int, default=1, help='repeat every measurement')
    parser.add_argument('--priorities', default='0',
                        help='SCHED_FIFO priorities of both ends to measure at, comma-'
                             'separated (chrt; 0: normal priority; default: %(default)s)')
    parser.add_argument('--port', type=int, default=46000 + os.getpid() % 1000 * 4)
    parser.add_argument('--channel', default='239.74.180.1')
    parser.add_argument('--record', action='store_true',
                        help='write docs/benchmarks/canopen.md')
    return parser


def set_priority(priority: int) -> None:
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    else:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def prio_name(priority: int) -> str:
    return f'SCHED_FIFO {priority}' if priority else 'normal'


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    record = BenchmarkRecord('canopen', 'CANopen drives: cycle rates over udp_multicast')
    rates = [float(r) for r in args.rates.split(',')]
    priorities = [int(p) for p in args.priorities.split(',')]
    lock, wall = [], []
    for rnd in range(args.rounds):
        for prio in priorities:
            set_priority(prio)
            with emulator(args.channel, args.port, prio):
                cfg = bus_config(1000.0, args.port, args.channel, 1.0)
                lock.append({'priority': prio, **lockstep_rate(cfg, args.lockstep_ticks)})
                r = lock[-1]['reply_ms']
                print(f'round {rnd + 1} {prio_name(prio)} lockstep: {lock[-1]["rate_hz"]:.0f} '
                      f'ticks/s, reply p50 {r["p50"]:.3f} p99 {r["p99"]:.3f} max '
                      f'{r["max"]:.3f} ms', flush=True)
            for rate in rates:
                with emulator(args.channel, args.port, prio):
                    w = wall_rate(bus_config(rate, args.port, args.channel, args.duration),
                                  args.duration)
                wall.append({'priority': prio, **w})
                print(f'round {rnd + 1} {prio_name(prio)} wall {rate:g} Hz: answered '
                      f'{w["answered_hz"]:.1f} Hz, {w["missing"]} TPDO1s missing, '
                      f'{w["late"]} late wake-ups, {w["skipped"]} slots skipped, held '
                      f'{w["held"]}{", fault " + w["fault"] if w["fault"] else ""}', flush=True)
    set_priority(0)
    best = {}
    for prio in priorities:
        runs = [w for w in wall if w['priority'] == prio]
        held = {w['rate_hz'] for w in runs if w['held']} - {
            w['rate_hz'] for w in runs if not w['held']}
        best[prio] = max(held) if held else None
        print(f'{prio_name(prio)}: highest rate held in every round: '
              f'{f"{best[prio]:g} Hz" if best[prio] else "none"}')
    if not args.record:
        return 0
    lines = [
        f'Backend and emulator in two processes over `udp_multicast`, a plain loop '
        f'(`bench/benchmark_canopen.py --rounds {args.rounds} --duration {args.duration:g} '
        f'--priorities {args.priorities}`). Each tick: SYNC, two TPDO1s back, two RPDO1s '
        f'out (5 frames; each process also reads its own frames back, multicast loops '
        f'them). *Priority*: both processes at normal priority, or both under SCHED_FIFO '
        f'(`chrt -f`), as a deployment runs its real-time loop.', '',
        '## 1. Lockstep', '',
        '| priority | ticks | ticks/s | SYNC -> TPDO1s p50 [ms] | p99 [ms] | max [ms] |',
        '|---|---|---|---|---|---|']
    for r in lock:
        q = r['reply_ms']
        lines.append(f'| {prio_name(r["priority"])} | {r["ticks"]} | {r["rate_hz"]:.0f} | '
                     f'{q["p50"]:.3f} | {q["p99"]:.3f} | {q["max"]:.3f} |')
    lines += ['', '## 2. Wall clock, absolute schedule', '',
              f'{args.duration:g} s per rate. *Answered*: ticks whose TPDO1s came within '
              'half a period. *Held*: >= 99 % answered, no slot skipped, no drive fault.',
              '', '| priority | rate [Hz] | answered [Hz] | TPDO1s missing | late wake-ups | '
              'slots skipped | SYNC -> TPDO1s p99 [ms] | drive fault | held |',
              '|---|---|---|---|---|---|---|---|---|']
    for w in wall:
        lines.append(f'| {prio_name(w["priority"])} | {w["rate_hz"]:g} | '
                     f'{w["answered_hz"]:.1f} | {w["missing"]} | {w["late"]} | '
                     f'{w["skipped"]} | {w["reply_ms"]["p99"]:.3f} | '
                     f'{w["fault"][:90] or "-"} | {"yes" if w["held"] else "no"} |')
    lines += ['', 'Highest rate held in every round: ' + ', '.join(
        f'{prio_name(p)} {f"{b:g} Hz ({1e3 / b:g} ms)" if b else "none"}'
        for p, b in best.items()) + '. `plant.canopen.min_period_s` takes the shortest '
        'period held; the backend refuses a shorter one on the wall clock (`ConfigError`).',
        '', 'The machine is shared by several engineers (2 cores); the load average above '
        'says how busy it was.']
    print(f'wrote {record.write(chr(10).join(lines))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
