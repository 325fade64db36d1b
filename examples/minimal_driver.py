"""A minimal hardware driver, independent of rehab_plant: start here to connect a robot.

It behaves like a position-sensing robot under ros2_control: it publishes
/joint_states (positions only; velocity NaN, as joint_state_broadcaster does for a
position-only joint) at 1 kHz on an absolute schedule, and applies the newest
/effort_controller/commands (zero-order hold).  Until the first command its brake
holds the arm still, as a real arm's brake does until its controller is active:
released at start, gravity would pull joint 1 past 1 rad in about 0.3 s, before a
controller that starts slowly (a loaded machine) has sent anything.  Its
"robot" is two decoupled joints with inertia, viscous friction and gravity:
I_j q_j'' = tau_j - b_j q_j' - c_j cos(q_j), integrated with 10 Euler sub-steps.

    python examples/minimal_driver.py --duration 6 --stats out.json
    python examples/minimal_driver.py --names joint2,gripper,joint1 ...   # as a broadcaster
    python examples/minimal_driver.py ... --trajectory arm.npz   # q, q', torque per tick

``--names`` lists /joint_states ``name`` in the order it publishes them (the robot's
two joints, in any order, among others, as joint_state_broadcaster does); velocities
are NaN for every joint, efforts are filled.  ``--joints`` are the two joints its
effort controller drives (``data[i]`` -> ``joints[i]``).

**What it leaves out.**  It imports nothing of this project: it proves that a driver
written from the contract page alone can run the graph.  So it has only the contract's
minimum: the watchdog (zero torque, not a braking stop), the command's age from the
sample it answers, and the absolute schedule.  It has no e-stop latch or
``~/reset_estop``, no position or velocity limits, no category-1 stop with gravity
compensation, no start-up timeout, no lifecycle and no /diagnostics.  For a real arm,
write a backend instead (``read()`` and ``write()``, about 40 lines:
examples/serial_backend.py) and the robot side gives it all of them
(docs/guides/connect-robot.md).
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

INERTIA = (0.36, 0.04)      # kg m^2
FRICTION = (0.05, 0.01)     # N m s
GRAVITY = (7.0, 1.3)        # N m


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--duration', type=float, default=5.0, help='at most this long')
    parser.add_argument('--stats', required=True)
    parser.add_argument('--rt-priority', type=int, default=0,
                        help='SCHED_FIFO priority of every thread, as a real driver runs '
                             '(0: the normal scheduler)')
    parser.add_argument('--joints', default='joint1,joint2',
                        help="the effort controller's joints, data[i] -> joints[i]")
    parser.add_argument('--names', default=None,
                        help='/joint_states name, in publishing order (default --joints)')
    parser.add_argument('--trajectory', default=None,
                        help='write the arm per tick (position_rad, velocity_radps, '
                             'torque_nm, watchdog) to this .npz')
    args = parser.parse_args()
    joints = args.joints.split(',')
    names = args.names.split(',') if args.names else joints
    rclpy.init()
    node = rclpy.create_node('minimal_driver')
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    # the command reader keeps 10 (as ros2_control's command subscribers): two commands
    # that arrive between two takes are both counted, and the newest applies
    command_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, '/joint_states', qos)
    command = [0.0, 0.0]
    received = [0]
    sent_stamps: dict[int, int] = {}  # stamps of our samples -> tick ...
    answered: set[int] = set()        # ... and those a command answered (its label)
    last_command_tick = [None]
    tick = [0]

    def on_command(msg: Float64MultiArray) -> None:
        if len(msg.data) == 2 and all(math.isfinite(v) for v in msg.data):
            # The contract: a command is as old as the sample it answers (its label),
            # from its arrival only without one; an older answer never replaces a newer.
            answers = tick[0]
            label = msg.layout.dim[0].label if msg.layout.dim else ''
            if label.startswith('stamp_ns=') and label[9:].isdigit():
                stamp = int(label[9:])
                if stamp in sent_stamps:
                    answered.add(stamp)
                    answers = sent_stamps[stamp]
            if last_command_tick[0] is not None and answers < last_command_tick[0]:
                return
            command[:] = list(msg.data)
            received[0] += 1
            last_command_tick[0] = answers
    node.create_subscription(Float64MultiArray, '/effort_controller/commands', on_command,
                             command_qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if args.rt_priority:
        try:
            for tid in os.listdir('/proc/self/task'):
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError as err:
            print(f'warning: --rt-priority {args.rt_priority} refused: {err}', flush=True)
    # Wait for the controller side: a reader of our samples and a writer of commands
    # (before, the arm would fall under gravity with no one to hold it).
    while pub.get_subscription_count() < 1 or \
            node.count_publishers('/effort_controller/commands') < 1:
        executor.spin_once(timeout_sec=0.05)
    q, v = [0.0, 0.0], [0.0, 0.0]
    dt, ticks = 1e-3, int(args.duration * 1000)
    start = time.monotonic()
    # sample k's stamp is its nominal instant, start + k dt on the system clock: the
    # state is integrated to exactly that instant, and a late wake-up must not move it
    # (two stamps in one tick would be one duplicated sample to the graph)
    start_ns = node.get_clock().now().nanoseconds
    positions, velocities, torques, stopped = [], [], [], []
    watchdog_ticks = skipped_ticks = 0
    controlled_max = [0.0, 0.0]    # max |q| over the ticks with a fresh command
    # Python's cyclic garbage collector may stop the loop for tens of ms once the
    # per-tick lists grow (a full collection walks them all): off while the loop runs
    gc.disable()
    k = 0
    while k < ticks:
        tick[0] = k
        # The driver contract: no fresh command for 20 ticks -> zero torque; the
        # controller side gone for 0.5 s -> the session is over.
        age = None if last_command_tick[0] is None else k - last_command_tick[0]
        if age is not None and age > 500:
            break
        torque = command if age is not None and age <= 20 else [0.0, 0.0]
        watchdog_ticks += age is not None and age > 20
        if age is not None and age <= 20:            # while a controller holds the arm
            controlled_max[:] = [max(controlled_max[j], abs(q[j])) for j in (0, 1)]
        msg = JointState()
        stamp_ns = start_ns + k * 1_000_000
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        sent_stamps[stamp_ns] = k
        msg.name = list(names)
        msg.position = [q[joints.index(n)] if n in joints else 0.0 for n in names]
        msg.velocity = [float('nan')] * len(names)
        if args.names:
            msg.effort = [torque[joints.index(n)] if n in joints else 0.0 for n in names]
        pub.publish(msg)
        positions.append(list(q))
        velocities.append(list(v))
        torques.append(list(torque))
        stopped.append(age is None or age > 20)
        executor.spin_once(timeout_sec=0.0)          # take a command even when late
        while True:                                   # absolute schedule, no drift
            remaining = start + (k + 1) * dt - time.monotonic()
            if remaining <= 0:
                break
            executor.spin_once(timeout_sec=remaining)
        # The next sample is the tick that is due now: a tick this process woke too
        # late for is skipped (counted), as a real-time loop does, not made up with a
        # burst of old samples, and so is one already half a period late (it would
        # reach the controller together with the next, and the controller answers the
        # newest only).  The arm moves on meanwhile, under the torque applied.
        now = time.monotonic()
        due = max(k + 1, int((now - start) / dt))
        if now - (start + due * dt) > dt / 2:
            due += 1
            while (remaining := start + due * dt - time.monotonic()) > 0:
                executor.spin_once(timeout_sec=remaining)
        due = min(due, ticks)
        skipped_ticks += due - k - 1
        if age is not None:                           # braked until the first command
            for _ in range(10 * (due - k)):
                for j in range(2):
                    acc = (torque[j] - FRICTION[j] * v[j]
                           - GRAVITY[j] * math.cos(q[j])) / INERTIA[j]
                    q[j] += v[j] * dt / 10
                    v[j] += acc * dt / 10
        k = due
    gc.enable()
    answered_ticks = [sent_stamps[s] for s in answered]
    with open(args.stats, 'w') as f:
        json.dump({'ticks': tick[0], 'commands_received': received[0],
                   'samples_published': len(sent_stamps), 'samples_answered': len(answered),
                   # the samples from the first to the last answered one: the share
                   # answered there (a skipped tick published no sample)
                   'samples_in_answered_window': sum(
                       min(answered_ticks) <= t <= max(answered_ticks)
                       for t in sent_stamps.values()) if answered_ticks else 0,
                   'watchdog_ticks': watchdog_ticks, 'skipped_ticks': skipped_ticks,
                   'wall_s': time.monotonic() - start, 'final_position_rad': q,
                   'max_abs_position_controlled_rad': controlled_max,
                   'max_abs_position_rad': [max(abs(p[j]) for p in positions) for j in (0, 1)]},
                  f)
    if args.trajectory:
        import numpy as np
        np.savez(args.trajectory, position_rad=np.array(positions),
                 velocity_radps=np.array(velocities), torque_nm=np.array(torques),
                 watchdog=np.array(stopped))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
