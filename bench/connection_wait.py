#!/usr/bin/env python3
"""Does the lifecycle manager's order make the activation's connection wait
(``runtime.expect_readers``) unnecessary?  Short lockstep graphs brought up by
bringup's lifecycle manager, with the wait bringup configures and without it (each
node then waits only for one reader and one publisher of its own topics); a run that
does not end in time stalled (the lockstep lost a first message).

    .venv/bin/python bench/connection_wait.py --runs 10

Prints one line per run and the stall counts; writes docs/benchmarks/connection_wait.md.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMES = ('reference', 'observer', 'controller', 'plant')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=10, help='runs per variant')
    parser.add_argument('--duration', type=float, default=0.5, help='simulated seconds a run')
    parser.add_argument('--timeout', type=float, default=30.0,
                        help='seconds after activation before a run counts as stalled')
    parser.add_argument('--domain-id', type=int, default=91)
    parser.add_argument('--no-record', action='store_true',
                        help='print only; do not write docs/benchmarks/connection_wait.md')
    return parser


def one_run(args, wait: bool, run_dir: Path, node) -> tuple[bool, float]:
    """(stalled, seconds from the plant's activation to its exit)."""
    from rehab_bringup.lifecycle import LifecycleManager
    from rehab_bringup.nodes import module_of, plant_start_parameters
    params = {'runtime.clock': 'sim', 'runtime.log_dir': str(run_dir),
              'run.duration_s': str(args.duration), 'run.settle_s': str(args.duration / 4),
              'runtime.autostart': 'false',
              'use_sim_time': 'false'}
    if wait:
        params.update(plant_start_parameters('output_feedback', 'sim', NAMES[:3]))
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', REHAB_REALTIME='off')
    procs = {}
    for name in NAMES:
        cmd = [sys.executable, '-m', module_of(name), '--ros-args',
               '--params-file', str(ROOT / 'config' / 'rehab.yaml'),
               '--params-file', str(ROOT / 'config' / 'scenarios.yaml')]
        for k, v in params.items():
            cmd += ['-p', f'{k}:={v}']
        procs[name] = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        def check() -> None:
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            if dead:
                raise RuntimeError(f'node processes exited during the bring-up: {dead}')
        LifecycleManager(node, lambda s: _spin(node, s), check).bring_up(NAMES)
        start = time.monotonic()
        while procs['plant'].poll() is None and time.monotonic() - start < args.timeout:
            time.sleep(0.05)
        return procs['plant'].poll() is None, time.monotonic() - start
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def _spin(node, seconds: float) -> None:
    import rclpy
    rclpy.spin_once(node, timeout_sec=seconds)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id),
                      ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    import rclpy

    from rehab_analysis.bench_record import BenchmarkRecord
    record = BenchmarkRecord('connection_wait', 'The activation\'s connection wait')
    rclpy.init(args=['connection_wait'])
    node = rclpy.create_node('connection_wait_bench')
    results: dict[str, list[bool]] = {'with the wait': [], 'without it': []}
    try:
        for i in range(args.runs):
            for variant, wait in (('with the wait', True), ('without it', False)):
                with tempfile.TemporaryDirectory(prefix='rehab_cw_') as tmp:
                    stalled, seconds = one_run(args, wait, Path(tmp), node)
                results[variant].append(stalled)
                print(f'run {i + 1} {variant}: {"STALLED" if stalled else "ended"} '
                      f'after {seconds:.1f} s', flush=True)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    rows = [f'| {v} | {len(r)} | {sum(r)} |' for v, r in results.items()]
    body = '\n'.join([
        f'Lockstep output feedback, {args.duration:g} s simulated, separate processes, '
        f'brought up by `rehab_bringup.lifecycle.LifecycleManager` (configure all, then '
        f'activate reference, observer, controller, plant).  "Without it": no '
        f'`runtime.expect_readers`, so each activation waits only for one reader and one '
        f'publisher of its own topics.  A run that has not ended {args.timeout:g} s after '
        f'the plant\'s activation counts as stalled.', '',
        '| variant | runs | stalled |', '|---|---|---|', *rows, '',
        f'`{" ".join(["bench/connection_wait.py", *sys.argv[1:]])}`'])
    print(body)
    if not args.no_record:
        print(f'written: {record.write(body)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
