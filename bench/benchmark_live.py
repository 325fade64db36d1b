#!/usr/bin/env python3
"""What `bringup.py --live` costs the loop: lockstep speed without it, with it idle,
and with a viewer subscribed to every channel (alternating runs, medians).

    .venv/bin/python bench/benchmark_live.py --duration 10 --rounds 2

Prints the real-time factor of each variant and the live node's CPU time.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import asyncio
import json
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def viewer(port: int, stop: threading.Event, counts: list[int]) -> None:
    """A Foxglove WebSocket client subscribed to every channel, counting messages."""
    import websockets

    async def run():
        for _ in range(600):
            try:
                ws = await websockets.connect(f'ws://127.0.0.1:{port}',
                                              subprotocols=['foxglove.sdk.v1'])
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            return
        async with ws:
            subscribed = set()
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(frame, bytes):
                    counts[0] += 1
                    continue
                op = json.loads(frame)
                if op['op'] == 'advertise':
                    new = [c['id'] for c in op['channels'] if c['id'] not in subscribed]
                    subscribed.update(new)
                    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                        {'id': i, 'channelId': i} for i in new]}))
    asyncio.run(run())


def one_run(variant: str, duration: float, domain_id: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir, summary = Path(tmp) / 'run', Path(tmp) / 's.json'
        port = free_port()
        cmd = [sys.executable, str(ROOT / 'scripts' / 'bringup.py'), '--duration', str(duration),
               '--settle', str(min(5.0, duration / 4)), '--quiet', '--domain-id', str(domain_id),
               '--run-dir', str(run_dir), '--summary-json', str(summary)]
        if variant != 'no live view':
            cmd += ['--live', str(port)]
        stop, counts, thread = threading.Event(), [0], None
        if variant == 'live view + viewer':
            thread = threading.Thread(target=viewer, args=(port, stop, counts), daemon=True)
            thread.start()
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=600)
        stop.set()
        if thread is not None:
            thread.join(timeout=5)
        result = {'rtf': json.loads(summary.read_text())['real_time_factor'],
                  'viewer_messages': counts[0]}
        log = run_dir / 'live.log'
        if log.exists():
            m = re.search(r'the process ([0-9.]+) s', log.read_text())
            result['live_cpu_s'] = float(m.group(1)) if m else None
        return result


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=10.0, metavar='S')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID',
                                                                            '45')))
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    variants = ('no live view', 'live view, no viewer', 'live view + viewer')
    results = {v: [] for v in variants}
    for r in range(args.rounds):
        for v in variants:
            results[v].append(one_run(v, args.duration, args.domain_id))
            print(f'round {r + 1}: {v}: {results[v][-1]}', flush=True)
    print(f'\nlockstep, separate processes, output feedback, {args.duration:g} s, '
          f'load {os.getloadavg()[0]:.2f}')
    print('| variant | RTF (median) | live node CPU [s] | messages to the viewer |')
    print('|---|---|---|---|')
    for v in variants:
        runs = results[v]
        cpu = [r['live_cpu_s'] for r in runs if r.get('live_cpu_s') is not None]
        print(f'| {v} | {statistics.median(r["rtf"] for r in runs):.3f} | '
              f'{statistics.median(cpu) if cpu else "-"} | '
              f'{statistics.median(r["viewer_messages"] for r in runs):.0f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
