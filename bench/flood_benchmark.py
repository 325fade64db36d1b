#!/usr/bin/env python3
"""A flood of bad commands at 2 kHz against the plant: are the good ones delayed?

    .venv/bin/python bench/flood_benchmark.py --seconds 5 [--flooder raw]

Runs the plant (wall clock, as a driver) and, in this process, a good controller
that answers every /joint_states with a command labelled with its stamp, plus, in a
process of its own, a second publisher that sends bad commands (NaN, empty,
over-long) at 2 kHz on /effort_controller/commands.  second_publisher_response is
set to warn, else the plant would (rightly) stop the arm the moment the flood
appears.  Twice, without and with the flood.  The requirement (issue 10) is that the
flood delays the good commands by no more than one tick (1 ms).

Printed, over the flood's own window (the ticks between its first and last message;
the whole run without a flood): the plant's sample-to-command latency p50 / p99 /
max (sample stamp to the command's reception at the plant), the age of the command
applied at each tick (0: the answer to the last sample was there in time), good
commands and ticks, plant stop ticks and watchdog trips, bad sent and counted, and
the CPU of each process.

``--realtime on`` runs the plant and the good controller as ``bringup.py --clock wall``
runs them (SCHED_FIFO 80 for every thread of the plant, 70 for the controller, memory
locked); the flooder, a rogue process, keeps the normal scheduler.  ``off`` (default):
every process on the normal scheduler, as the tests run.

``--flooder typed`` (default) builds and serializes each message in Python, as a
rogue rclpy node would; it runs on the same 2 cores and takes CPU from the graph.
``--flooder raw`` publishes pre-serialized bytes: it models an attacker on another
host (the plant still receives, takes and refuses every message), so it shows what
the flood costs the plant itself.  Report both.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rehab_analysis.graph_log import load_tick_log

ROOT = Path(__file__).resolve().parents[1]
DT_NS = 1_000_000


def process_cpu_s(pid: int) -> float:
    """User + system CPU of a live process [s] (Linux /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def window_figures(work: Path, window_ns: tuple[int, int] | None) -> dict:
    """The plant's per-tick log over the flood's window (whole run if None)."""
    stats = json.loads((work / 'plant.json').read_text())
    log = load_tick_log(work, 'plant')
    n = stats['ticks_completed']
    first, last = 0, n
    if window_ns is not None:
        origin = stats['wall_origin_ns']
        first = max(0, (window_ns[0] - origin) // DT_NS)
        last = min(n, (window_ns[1] - origin) // DT_NS + 1)
    latency = log['command_latency_ms'][first:last]
    latency = latency[np.isfinite(latency)]
    age = log['command_age_ticks'][first:last]
    age = age[np.isfinite(age)].astype(int)
    return {
        'latency_ms': [float(np.percentile(latency, 50)), float(np.percentile(latency, 99)),
                       float(latency.max())] if len(latency) else [np.nan] * 3,
        'age_ticks': [int((age == a).sum()) for a in (0, 1, 2)] + [int((age >= 3).sum())],
        'good': len(latency), 'ticks': last - first,
        'stop_ticks': int(log['plant_stop'][first:last].sum()),
        'watchdog_trips': stats['command_watchdog_trips'],
        'counted': sum(stats['rejected'].values()),
        'late_commands': stats['late_commands'], 'limit_stop': stats['limit_stop'],
        'samples_skipped': stats['samples_skipped'],
        'commands_received': stats['commands_received'],
    }


# as scripts/bringup.py (RT_PRIORITY) runs the plant and the controller with --clock wall
PLANT_RT_PRIORITY, CONTROLLER_RT_PRIORITY = 80, 70


def set_scheduler(priority: int) -> None:
    """Every thread of this process: SCHED_FIFO ``priority``, or the normal one (0)."""
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    for tid in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
        except ProcessLookupError:
            pass


def normal_scheduler() -> None:
    """preexec_fn: a child of a SCHED_FIFO thread would inherit it."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def run(seconds: float, flood: str | None, domain_id: int, work: Path,
        realtime: bool = False) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from rehab_msgs_py import topics
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    params = {'runtime.clock': 'wall', 'runtime.log_dir': str(work),
              'run.mode': 'state_feedback', 'run.duration_s': seconds + 60.0,
              'safety.second_publisher_response': 'warn',
              'safety.plant_position_lower_rad': [-9.0, -9.0],
              'safety.plant_position_upper_rad': [9.0, 9.0]}
    if realtime:
        params.update({'runtime.rt_priority': PLANT_RT_PRIORITY,
                       'runtime.rt_lock_memory': 'true'})
    cmd = [sys.executable, '-m', 'rehab_robot.node', '--ros-args',
           '--params-file', str(ROOT / 'config' / 'rehab.yaml'),
           '--params-file', str(ROOT / 'config' / 'scenarios.yaml')]
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    work.mkdir(parents=True, exist_ok=True)
    with open(work / 'plant.log', 'w') as log:
        plant = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    os.environ.update(env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('good_controller', context=ctx)
    pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)
    answered = [0]

    def answer(msg):      # gravity-ish hold so the arm stays in range
        stamp = topics.stamp_to_ns(msg.header.stamp)
        pub.publish(topics.command_msg([7.0, 1.2], stamp))
        answered[0] += 1
    node.create_subscription(JointState, topics.JOINT_STATES, answer, topics.QOS_DATA_REALTIME)
    out: dict = {'window_ns': None, 'sent': 0, 'flooder_cpu_s': 0.0, 'acked': True}
    flood_proc = None
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    if realtime:     # the controller's process: this one, all its threads (DDS's too)
        set_scheduler(CONTROLLER_RT_PRIORITY)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and not answered[0]:
            ex.spin_once(timeout_sec=0.05)
        cpu0 = (process_cpu_s(plant.pid), time.process_time(), time.monotonic())
        if flood:
            # its own process: a flooder thread here would take the GIL from the good
            # controller and delay it by itself, whatever the plant does
            flood_proc = subprocess.Popen(
                [sys.executable, __file__, '--as-flooder', flood, '--seconds', str(seconds)],
                env=env, stdout=subprocess.PIPE, text=True, cwd=ROOT,
                preexec_fn=normal_scheduler)
        end = time.monotonic() + seconds
        # the good controller answers all along, also while the flooder finishes
        while time.monotonic() < end or (flood_proc is not None and flood_proc.poll() is None
                                         and time.monotonic() < end + 60):
            ex.spin_once(timeout_sec=0.01)
        if flood_proc is not None:
            report = flood_proc.communicate(timeout=60)[0]
            first, last, sent, cpu = report.split()[-4:]
            out.update(window_ns=(int(first), int(last)), sent=int(sent),
                       flooder_cpu_s=float(cpu), acked='NOT' not in report)
            end = time.monotonic() + 0.3          # the last bad ones are taken too
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
        out['run_s'] = time.monotonic() - cpu0[2]
        out['plant_cpu_s'] = process_cpu_s(plant.pid) - cpu0[0]
        out['controller_cpu_s'] = time.process_time() - cpu0[1]
    finally:
        if flood_proc is not None and flood_proc.poll() is None:
            flood_proc.kill()
            flood_proc.wait()
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=30)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        set_scheduler(0)
    out['answered'] = answered[0]
    return {**out, **window_figures(work, out['window_ns'])}


def flooder(kind: str, seconds: float) -> int:
    """Bad commands (NaN, empty, 64 values) at 2 kHz for ``seconds``; print the first
    and last send time [ns], the count and this loop's CPU [s]."""
    import rclpy
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from rehab_msgs_py import topics
    rclpy.init()
    node = rclpy.create_node('flooder')
    # deep enough that the flooder's own history never drops one before it is sent
    qos = QoSProfile(depth=1000, reliability=topics.QOS_DATA_REALTIME.reliability)
    pub = node.create_publisher(Float64MultiArray, topics.COMMANDS, qos)
    end = time.monotonic() + 30
    while time.monotonic() < end and pub.get_subscription_count() < 1:
        time.sleep(0.01)
    bad = [Float64MultiArray(data=[float('nan'), 0.0]), Float64MultiArray(data=[]),
           Float64MultiArray(data=[1.0] * 64)]
    if kind == 'raw':
        bad = [serialize_message(m) for m in bad]
    cpu0 = time.process_time()
    first = time.time_ns()
    sent, next_t = 0, time.perf_counter()
    end = next_t + seconds
    while time.perf_counter() < end:
        pub.publish(bad[sent % 3])
        sent += 1
        next_t += 0.0005
        time.sleep(max(0.0, next_t - time.perf_counter()))
    last = time.time_ns()
    cpu = time.process_time() - cpu0
    # every one delivered (acknowledged by the plant's reader) before we exit: what the
    # plant did not count was then lost at the plant, not in this process's history
    from rclpy.duration import Duration
    acked = pub.wait_for_all_acked(Duration(seconds=20.0))
    print(f'{"all acknowledged" if acked else "NOT ALL ACKNOWLEDGED"}: '
          f'{first} {last} {sent} {cpu:.3f}', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--domain-id', type=int, default=100,
                        help='ROS domain (default 100: ids 0..101 keep the DDS ports below '
                             'Linux\'s ephemeral ones)')
    parser.add_argument('--flooder', choices=('typed', 'raw'), default='typed',
                        help='typed: a rogue rclpy node on this host (default); raw: '
                             'pre-serialized bytes, an attacker elsewhere')
    parser.add_argument('--realtime', choices=('off', 'on'), default='off',
                        help='on: plant and controller under SCHED_FIFO, as bringup '
                             '--clock wall runs them')
    parser.add_argument('--as-flooder', choices=('typed', 'raw'), help=argparse.SUPPRESS)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.as_flooder:
        return flooder(args.as_flooder, args.seconds)
    print(f'load before: {os.getloadavg()}; realtime {args.realtime}, flooder {args.flooder}')
    with tempfile.TemporaryDirectory(prefix='flood_') as tmp:
        tmp = os.environ.get('FLOOD_KEEP', tmp)
        for flood in (None, args.flooder):
            work = Path(tmp) / (flood or 'clean')
            r = run(args.seconds, flood, args.domain_id, work, args.realtime == 'on')
            lat, age = r['latency_ms'], r['age_ticks']
            stop_note = f", LIMIT STOP {r['limit_stop']}" if r['limit_stop'] else ''
            print(f"{'flood (' + flood + ')' if flood else 'no flood'}: latency p50 "
                  f"{lat[0]:.3f} / p99 {lat[1]:.3f} / max {lat[2]:.1f} ms; applied command "
                  f"age 0/1/2/3+ ticks {age}; good commands {r['good']} of {r['ticks']} "
                  f"ticks; plant stop ticks {r['stop_ticks']}, watchdog trips "
                  f"{r['watchdog_trips']}{stop_note}; bad sent {r['sent']}"
                  f"{'' if r['acked'] else ' (NOT all acknowledged)'}, counted "
                  f"{r['counted']}; "
                  f"CPU [s] plant {r['plant_cpu_s']:.2f}, controller "
                  f"{r['controller_cpu_s']:.2f}, flooder {r['flooder_cpu_s']:.2f} "
                  f"in {r['run_s']:.1f} s; samples skipped by the plant {r['samples_skipped']}"
                  f", answered by the controller {r['answered']} (the plant received "
                  f"{r['commands_received']} good commands in all)", flush=True)
    print(f'load after: {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
