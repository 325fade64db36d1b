#!/usr/bin/env python3
"""How long a reliable DDS reader stays blocked after it lost samples, per heartbeat period.

    .venv/bin/python bench/dds_repair.py --stop-s 1.0 1.5

A writer process publishes at 1 kHz (reliable, KEEP_LAST 3000, as /clock and the
lockstep topics); a reader process is stopped (SIGSTOP) for ``--stop-s`` seconds, long
enough for its shared-memory port (512 descriptors by default) to overflow, then
resumed.  A reliable reader delivers in order, so the samples lost from the port hold
back every later one until the writer's next heartbeat lets the reader ask for them.
Printed per profile (Fast DDS's default heartbeat of 3 s; ours, config/fastdds.xml):
how long after SIGCONT the last sample sent before it arrived (the backlog), the
largest delay of any sample, and whether every sample arrived.  Measured, never
asserted: record ``uptime`` with the figures.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUR_PROFILE = ROOT / 'config' / 'fastdds.xml'


def _qos():
    from rehab_msgs_py.topics import QOS_CLOCK  # reliable, KEEP_LAST 3000: /clock's own
    return QOS_CLOCK


def writer(seconds: float) -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node('repair_writer')
    pub = node.create_publisher(Float64MultiArray, '/repair', _qos())
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(0.3)
    start, k = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        pub.publish(Float64MultiArray(data=[float(k), time.time()]))
        k += 1
        time.sleep(max(0.0, start + k * 1e-3 - time.monotonic()))
    time.sleep(1.0)                     # heartbeats for the last samples
    print(json.dumps({'sent': k}), flush=True)


def reader(out: str) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node('repair_reader')
    got = []
    node.create_subscription(Float64MultiArray, '/repair',
                             lambda m: got.append((m.data[0], m.data[1], time.time())), _qos())
    executor = EventsExecutor()
    executor.add_node(node)
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    while not stopping:
        executor.spin_once(timeout_sec=0.1)
    Path(out).write_text(json.dumps(got))


def measure(stop_s: float, profile: Path | None, domain_id: int, work: Path) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    out = work / f'got_{domain_id}.json'
    me = [sys.executable, __file__]
    read = subprocess.Popen([*me, '--as', 'reader', str(out)], env=env)
    write = subprocess.Popen([*me, '--as', 'writer', str(stop_s + 3.0)], env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        os.kill(read.pid, signal.SIGSTOP)
        time.sleep(stop_s)
        os.kill(read.pid, signal.SIGCONT)
        resumed = time.time()
        sent = json.loads(write.communicate(timeout=60)[0])['sent']
    finally:
        for proc in (write, read):
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)
                proc.terminate()
        read.wait(timeout=30)
    got = json.loads(out.read_text())
    # the backlog: every sample sent before the resume; cleared when its last one is in
    backlog = [t_recv - resumed for _, t_sent, t_recv in got if t_sent < resumed]
    return {'stop_s': stop_s, 'profile': 'ours' if profile else 'Fast DDS default',
            'sent': sent, 'received': len({int(k) for k, _, _ in got}),
            'backlog_cleared_s': max(backlog, default=None),
            'max_delay_s': max((t_recv - t_sent for _, t_sent, t_recv in got), default=None)}


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--stop-s', type=float, nargs='+', default=[1.0, 1.5])
    parser.add_argument('--domain-id', type=int, default=96)
    parser.add_argument('--as', dest='role', choices=('writer', 'reader'), help=argparse.SUPPRESS)
    parser.add_argument('arg', nargs='?', help=argparse.SUPPRESS)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.role == 'writer':
        writer(float(args.arg))
        return 0
    if args.role == 'reader':
        reader(args.arg)
        return 0
    print(f'load average {" ".join(Path("/proc/loadavg").read_text().split()[:3])}')
    print('| reader stopped [s] | profile | sent / received | backlog delivered after the '
          'resume [s] | max delay of a sample [s] |\n|---|---|---|---|---|')
    with tempfile.TemporaryDirectory(prefix='rehab_repair_') as tmp:
        d = args.domain_id
        for stop_s in args.stop_s:
            for profile in (None, OUR_PROFILE):
                r = measure(stop_s, profile, d, Path(tmp))
                d += 1
                print(f"| {stop_s} | {r['profile']} | {r['sent']} / {r['received']} | "
                      f"{r['backlog_cleared_s']:.3f} | {r['max_delay_s']:.3f} |", flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
