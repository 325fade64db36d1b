"""The robot side's ROS wiring: its sensor topics, its command intake and the
wall-clock loop thread.

``run`` is the node's rehab_robot.robot_run.RobotRun; ``sample`` publishes the next
sample (rehab_robot.node).
"""
from __future__ import annotations

import json
import threading
from collections.abc import Callable

from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.managed import ActivationRefused
from rehab_node_base.polled import PolledSubscription
from rehab_node_base.run_log import publish_latched
from rehab_node_base.wall_clock import wall_ns

__all__ = ['ArmSide']


class ArmSide:
    def __init__(self, node, run, sample: Callable[[], None]):
        self.node, self.run, self.sample = node, run, sample
        cfg, clock = node.cfg, node.clock_mode
        # what the law reads (its registered capabilities): the measured velocity unless
        # it takes the observer's estimate; the handle force on the critical path if used
        self.velocity_sensor = not cfg.law.uses_velocity_estimate
        self.wrench_first = cfg.law.uses_force
        # /clock every n ticks: 1 (default) for a recorder; bringup sets 50 without one,
        # as Gazebo publishes /clock at a publish_rate below its step rate.
        self.clock_every = node.rt.clock_period_ticks
        self.thread: threading.Thread | None = None
        qos = topics.data_qos(clock)
        self.pub_state = node.create_recorded_publisher(JointState, topics.JOINT_STATES, qos)
        self.pub_truth = node.create_recorded_publisher(JointState, topics.GROUND_TRUTH, qos)
        self.pub_wrench = node.create_recorded_publisher(WrenchStamped, topics.WRENCH, qos)
        self.pub_clock = (node.create_publisher(Clock, topics.CLOCK, topics.QOS_CLOCK)
                          if clock == 'sim' else None)
        self.pub_run_info = node.create_publisher(String, topics.RUN_INFO, topics.QOS_LATCHED)
        # the readers of the topics we write (none named: the sensor topic, by one)
        self.start_readers = {t: n for t, n in node.readiness.expected_readers.items()
                              if any(p.topic_name == t for p in node.publishers)} \
            or {topics.JOINT_STATES: 1}
        # Lockstep: the executor delivers commands (each answer moves time on).  Wall
        # clock: the loop thread takes them at each tick (PolledSubscription), so a
        # flood of bad commands wakes no executor and cannot queue up the good ones.
        self.command_reader = None
        if clock == 'sim':
            node.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command,
                                     qos, raw=True, counted_by_callback=True)
        else:
            node.counts.received.setdefault(topics.COMMANDS, 0)
            self.command_reader = PolledSubscription(node, Float64MultiArray, topics.COMMANDS,
                                                     topics.QOS_COMMAND_READER)
        node.watch.watch(topics.COMMANDS)

    def publish(self, stamp: int, position, velocity, force, true_q, true_dq) -> None:
        """One sample, stamped with its nominal sampling instant; the topics besides the
        sensor's only where someone listens (a recorder, the reference)."""
        wire = self.node.wire
        if self.wrench_first and force is not None:   # critical path (model-based law)
            self.pub_wrench.publish(wire.wrench_out(stamp, force))
        self.pub_state.publish(wire.state_out(
            stamp, position, velocity if self.velocity_sensor else None))
        if self.pub_clock is not None and self.run.tick % self.clock_every == 0 \
                and self.pub_clock.get_subscription_count():
            self.pub_clock.publish(Clock(clock=topics.ns_to_stamp(stamp)))
        if not self.wrench_first and force is not None \
                and self.pub_wrench.get_subscription_count():
            self.pub_wrench.publish(wire.wrench_out(stamp, force))
        if self.pub_truth.get_subscription_count():         # effort: for bags
            self.pub_truth.publish(wire.truth_out(stamp, true_q, true_dq,
                                                  self.run.last_applied_nm()))

    def take_commands(self) -> None:
        """Wall clock: the e-stop first, then every command waiting in the reader,
        oldest first."""
        estop = getattr(self.node, 'estop', None)
        if estop is not None and estop.polled is not None:
            estop.poll()
        while (taken := self.command_reader.take()) is not None:
            self.on_command(*taken)

    def on_command(self, msg, arrival: int | None = None) -> None:
        """``arrival``: when the middleware received it [ns] (now if not given)."""
        arrival = wall_ns() if arrival is None else arrival
        node = self.node
        node.counts.received[topics.COMMANDS] += 1
        try:
            torque, stamp = node.wire.decode_command(msg)
        except RehabError as err:
            node.counts.reject(topics.COMMANDS, err)
            return
        if self.run.take_command(torque, stamp, arrival):    # lockstep: time moved on
            if self.run.done:
                self.finish()
            else:
                self.sample()

    def activate(self) -> None:
        """Time starts once our writers see their readers (bringup activates the arm
        last: the other nodes are active by now).  Before that, commands are only
        counted (the wall loop is not running).  Time runs once per process."""
        node = self.node
        if node.started:
            raise ActivationRefused('time ran already in this process; start a new run')
        node.started = True
        node.readiness.when_connected(self.start_readers, {}, self.start, every=(
            self.take_commands if self.command_reader is not None else None))

    def start(self) -> None:
        self.node.get_logger().info('graph connected; time starts')
        self.run.mark_start()
        if self.node.clock_mode == 'sim':
            self.sample()
        else:
            self.thread = threading.Thread(target=self._wall_loop, daemon=True)
            self.thread.start()

    def _wall_loop(self) -> None:
        try:
            self.run.run_wall(self.sample, lambda: self.node.finished,
                              take_commands=self.take_commands)
        except Exception:
            # A signal shuts the context down under this thread: that is the end of
            # the run, not a crash (no traceback).  Anything else is a real error.
            if self.node.context.ok():
                raise
        finally:
            self.finish()

    def finish(self) -> None:
        if self.run.mark_end():
            self.node.get_logger().info(f'run complete: {self.run.tick} ticks')
        self.node.finished = True

    def write_results(self) -> None:
        """Stop the loop, write the log, send /rehab/run_info (latched, acked)."""
        node = self.node
        node.finished = True             # stops the wall-clock loop at its next tick
        if self.thread is not None:
            self.thread.join(timeout=2.0)
        if self.command_reader is not None and not (self.thread and self.thread.is_alive()):
            self.command_reader.destroy()     # no thread takes from it any more
            if getattr(node, 'estop', None) is not None and node.estop.polled is not None:
                node.estop.polled.destroy()
        stats = self.run.stats()
        node.write_log({}, stats)         # the per-tick log went out in chunks
        publish_latched(self.pub_run_info, node.get_logger(), json.dumps(
            {**stats, 'rejected': node.counts.rejected, 'counters': node.counts.counters},
            default=float))
