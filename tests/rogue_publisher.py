"""A rogue /joint_states publisher, for the attack tests (a real rclpy process).

It waits until the run's ground truth (/plant/ground_truth) is flowing, then, after
``--after`` seconds, creates its publisher (the moment a second publisher appears in
the graph, written to ``--stats`` as ``appeared_ns``, wall clock) and sends:

* ``constant``: [0.5, 0.5] rad at ``--rate-hz`` (500 Hz) until the end;
* ``single``: a sample with q2 = 1e200 rad (a bit flip), stamped like the arm's,
  5 times, 0.3 s apart (each one alone: no burst);
* ``ramp``: the true position plus an offset growing at ``--ramp-radps`` (a drifting
  spoof that starts where the arm is), at ``--rate-hz``.

Every sample is stamped with the system time (the stamp gate's window), joint names
joint1, joint2, no velocity.

    python tests/rogue_publisher.py --mode constant --after 4 --duration 12 --stats r.json
"""
from __future__ import annotations

import argparse
import json
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

SINGLES, SINGLE_SPACING_S = 5, 0.3     # single mode: isolated corrupt samples
QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


def sample(stamp_ns: int, position) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = ['joint1', 'joint2']
    msg.position = [float(v) for v in position]
    return msg


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--mode', choices=('constant', 'single', 'ramp'), required=True)
    parser.add_argument('--after', type=float, default=4.0, help='s after the truth flows')
    parser.add_argument('--duration', type=float, default=12.0, help='s of publishing at most')
    parser.add_argument('--rate-hz', type=float, default=500.0)
    parser.add_argument('--ramp-radps', type=float, default=1.0)
    parser.add_argument('--stats', required=True)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node('rogue')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    truth: list = []
    node.create_subscription(JointState, '/plant/ground_truth',
                             lambda m: truth.append(list(m.position)), QOS)
    stats = {'mode': args.mode, 'sent': 0}
    try:
        deadline = time.monotonic() + 120.0
        while not truth and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not truth:
            raise SystemExit('rogue: no ground truth seen')
        start = time.monotonic() + args.after
        while time.monotonic() < start:
            executor.spin_once(timeout_sec=0.01)
        pub = node.create_publisher(JointState, '/joint_states', QOS)
        stats['appeared_ns'] = time.time_ns()
        t0, period = time.monotonic(), 1.0 / args.rate_hz
        while time.monotonic() - t0 < args.duration:
            now = time.time_ns()
            if args.mode == 'constant':
                pub.publish(sample(now, (0.5, 0.5)))
            elif args.mode == 'single':
                # stamped with an instant of the arm's 1 ms grid, as a bit flip in a
                # real sample would be: the one after next, so that it still comes
                # before the arm's sample of that stamp when this process wakes up to
                # a millisecond late (with the next instant, a late wake-up on a loaded
                # machine sent all five after the arm's: duplicates, never judged).
                # The observer's reader keeps only the newest sample (best effort,
                # depth 1), so one may still be overwritten before it is taken:
                # SINGLES of them, each alone
                for _ in range(SINGLES):
                    time.sleep(SINGLE_SPACING_S)
                    now = time.time_ns()
                    pub.publish(sample(now - now % 1_000_000 + 2_000_000,
                                       (truth[-1][0], 1e200)))
                    stats['sent'] += 1
                    executor.spin_once(timeout_sec=0.0)
                break
            else:
                offset = args.ramp_radps * (time.monotonic() - t0)
                pub.publish(sample(now, [q + offset for q in truth[-1]]))
            stats['sent'] += 1
            executor.spin_once(timeout_sec=0.0)
            time.sleep(max(0.0, period - (time.monotonic() - t0) % period))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                  # the test ends us (SIGINT) when the run is over
    except Exception as err:  # noqa: BLE001 - rclpy after SIGINT: context invalid
        stats['error'] = f'{type(err).__name__}: {err}'
    finally:
        with open(args.stats, 'w') as f:
            json.dump(stats, f)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
