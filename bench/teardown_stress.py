#!/usr/bin/env python3
"""Hunt the rclpy teardown hang: run short lockstep graphs over and over and, when a
node is still alive a second after it announced its work written (the done marker of
rehab_node_base.exit_protocol), attach gdb and keep every thread's native stack.

    .venv/bin/python bench/teardown_stress.py --runs 50 --out results/teardown_stress

Prints one line per run and, at the end, how many runs had a node hang in teardown;
each hang leaves ``<out>/run_<i>/<node>.native-stack.txt``.  Needs gdb on PATH.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from rehab_bringup.nodes import name_of_module
from rehab_node_base.exit_protocol import read_done_code

ROOT = Path(__file__).resolve().parents[1]

GRACE_AFTER_MARKER_S = 1.0


def _pids_of(run_dir: Path) -> dict[str, int]:
    """Node name -> pid, for the node processes whose command line names run_dir."""
    out = {}
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            cmd = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        words = [w.decode(errors='replace') for w in cmd]
        if not any(str(run_dir) in w for w in words) or '-m' not in words:
            continue
        name = name_of_module(words[words.index('-m') + 1])
        if name is not None:
            out[name] = int(pid)
    return out


def _watch(run_dir: Path, stop: threading.Event, hangs: list[str]) -> None:
    marked: dict[str, float] = {}
    pids: dict[str, int] = {}
    while not stop.is_set():
        pids.update(_pids_of(run_dir))
        for log in run_dir.glob('*.log'):
            name = log.stem
            if name not in marked and read_done_code(log.read_text(errors='replace')) is not None:
                marked[name] = time.monotonic()
        for name, since in marked.items():
            pid = pids.get(name)
            if name in hangs or pid is None or time.monotonic() - since < GRACE_AFTER_MARKER_S:
                continue
            if Path(f'/proc/{pid}').exists():
                hangs.append(name)
                stack = subprocess.run(['gdb', '-batch', '-p', str(pid), '-ex',
                                        'thread apply all bt'], capture_output=True,
                                       text=True, timeout=60)
                (run_dir / f'{name}.native-stack.txt').write_text(stack.stdout + stack.stderr)
        time.sleep(0.05)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'teardown_stress')
    parser.add_argument('--domain-id', type=int, default=0)   # the tests use 1..101
    parser.add_argument('--mode', default='output_feedback')
    parser.add_argument('--record', action='store_true', help='record each run (a recorder '
                        'process too, as in the run where the hang was seen)')
    return parser


def main() -> int:
    parser = build_parser()
    args = parser.parse_args()
    if shutil.which('gdb') is None:
        parser.error('gdb is not on PATH')
    total_hangs = 0
    for i in range(args.runs):
        run_dir = args.out / f'run_{i}'
        shutil.rmtree(run_dir, ignore_errors=True)
        run_dir.mkdir(parents=True)
        hangs: list[str] = []
        stop = threading.Event()
        watcher = threading.Thread(target=_watch, args=(run_dir, stop, hangs), daemon=True)
        watcher.start()
        start = time.monotonic()
        done = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--mode',
                               args.mode, '--duration', '1', '--settle', '0.5', '--quiet',
                               '--domain-id', str(args.domain_id), '--run-dir', str(run_dir),
                               *(['--record', str(run_dir / 'bag')] if args.record else [])],
                              capture_output=True, text=True, timeout=300)
        stop.set()
        watcher.join()
        total_hangs += bool(hangs)
        print(f'run {i}: exit {done.returncode} in {time.monotonic() - start:.1f} s; '
              f'hung in teardown: {hangs or "none"}; load {os.getloadavg()[0]:.1f}', flush=True)
        if not hangs and done.returncode == 0:
            shutil.rmtree(run_dir, ignore_errors=True)
    print(f'{total_hangs} of {args.runs} runs had a node hang in teardown')
    return 0


if __name__ == '__main__':
    sys.exit(main())
