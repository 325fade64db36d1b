#!/usr/bin/env python3
"""A flood of bad commands at 2 kHz against the plant: are the good ones delayed?

    .venv/bin/python scripts/flood_benchmark.py --seconds 5

Runs the plant (wall clock, as a driver) and, in this process, a good controller
that answers every /joint_states with a command labelled with its stamp, plus, in a
process of its own, a second publisher that sends bad commands (NaN, empty,
over-long) at 2 kHz on /effort_controller/commands.  second_publisher_response is
set to warn, else the plant would (rightly) stop the arm the moment the flood
appears.  Twice, without and with the flood; prints the plant's sample-to-command
latency (p50 / p99 / max), the commands it answered, its watchdog trips and the
rejected count.  The requirement is that the flood delays the good commands by no
more than one tick (1 ms).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(seconds: float, flood: bool, domain_id: int, work: Path) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from rehab_msgs_py import topics
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    params = {'runtime.clock': 'wall', 'runtime.log_dir': str(work),
              'run.mode': 'state_feedback', 'run.duration_s': seconds + 30.0,
              'safety.second_publisher_response': 'warn',
              'safety.plant_position_limit_rad': [9.0, 9.0]}
    cmd = [sys.executable, '-m', 'rehab_plant.node', '--ros-args',
           '--params-file', str(ROOT / 'config' / 'rehab.yaml'),
           '--params-file', str(ROOT / 'config' / 'scenarios.yaml')]
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    plant = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, cwd=ROOT)
    os.environ.update(env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('good_controller', context=ctx)
    pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)

    def answer(msg):      # gravity-ish hold so the arm stays in range
        stamp = topics.stamp_to_ns(msg.header.stamp)
        pub.publish(topics.command_msg([7.0, 1.2], stamp))
    node.create_subscription(JointState, topics.JOINT_STATES, answer, topics.QOS_DATA_REALTIME)
    sent = [0]

    flood_proc = None
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and node.count_subscribers(topics.COMMANDS) < 1:
            ex.spin_once(timeout_sec=0.05)
        if flood:
            # its own process: a flooder thread here would take the GIL from the good
            # controller and delay it by itself, whatever the plant does
            flood_proc = subprocess.Popen(
                [sys.executable, __file__, '--flooder', '--seconds', str(seconds)],
                env=env, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        end = time.monotonic() + seconds
        # the good controller answers all along, also while the flooder finishes
        while time.monotonic() < end or (flood_proc is not None and flood_proc.poll() is None
                                         and time.monotonic() < end + 60):
            ex.spin_once(timeout_sec=0.01)
        if flood_proc is not None:
            sent[0] = int(flood_proc.communicate(timeout=30)[0].split()[-1])
    finally:
        if flood_proc is not None and flood_proc.poll() is None:
            flood_proc.kill()
            flood_proc.wait()
        plant.send_signal(2)
        plant.wait(timeout=30)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    stats = json.loads((work / 'plant.json').read_text())
    return {'latency_ms': stats['latency_ms'], 'commands': stats['commands_received'],
            'ticks': stats['ticks_completed'], 'watchdog_trips': stats['command_watchdog_trips'],
            'rejected': stats['rejected'], 'flood_sent': sent[0]}


def flooder(seconds: float) -> int:
    """Bad commands (NaN, empty, 64 values) at 2 kHz for ``seconds``; print the count."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from rehab_msgs_py import topics
    rclpy.init()
    node = rclpy.create_node('flooder')
    pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)
    end = time.monotonic() + 30
    while time.monotonic() < end and pub.get_subscription_count() < 1:
        time.sleep(0.01)
    bad = [Float64MultiArray(data=[float('nan'), 0.0]), Float64MultiArray(data=[]),
           Float64MultiArray(data=[1.0] * 64)]
    sent, next_t = 0, time.perf_counter()
    end = next_t + seconds
    while time.perf_counter() < end:
        pub.publish(bad[sent % 3])
        sent += 1
        next_t += 0.0005
        time.sleep(max(0.0, next_t - time.perf_counter()))
    print(f'sent {sent}', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--domain-id', type=int, default=199)
    parser.add_argument('--flooder', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.flooder:
        return flooder(args.seconds)
    print(f'load: {os.getloadavg()}')
    with tempfile.TemporaryDirectory(prefix='flood_') as tmp:
        for flood in (False, True):
            work = Path(tmp) / ('flood' if flood else 'clean')
            r = run(args.seconds, flood, args.domain_id, work)
            lat = r['latency_ms']
            print(f"{'with' if flood else 'without'} flood: latency p50 {lat['p50']:.3f} / p99 "
                  f"{lat['p99']:.3f} / max {lat['max']:.1f} ms; good commands {r['commands']} "
                  f"of {r['ticks']} ticks; watchdog trips {r['watchdog_trips']}; bad sent "
                  f"{r['flood_sent']}, rejected {r['rejected']}", flush=True)
    print(f'load: {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
