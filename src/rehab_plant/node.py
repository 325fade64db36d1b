"""Simulated plant node: the reference implementation of the hardware-driver contract.

Publishes /joint_states (positions; velocities only with a velocity sensor, i.e.
in the model-based and state-feedback modes), /interaction_wrench, the simulator's
/plant/ground_truth and, with the sim clock, /clock.  Consumes
/effort_controller/commands exactly as ros2_control's JointGroupEffortController
named ``effort_controller`` would.  The run itself (robot, guard, log, lockstep
matching, zero-order hold) is rehab_plant.plant_run; the wall-clock schedule is
rehab_plant.wall_schedule.  ``runtime.clock``: ``sim`` is the deterministic lockstep
(publish sample k, wait for the command answering it, apply, repeat); ``wall`` an
absolute 1 kHz schedule with the newest command held.

A managed node (rehab_node_base.managed): time starts at its activation, once our
writers see the readers in ``runtime.expect_readers`` (``topic=count,...``, from
bringup, which knows the graph); run alone, once someone reads /joint_states.

Run alone:  python -m rehab_plant.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import json
import threading
import time
from typing import NoReturn

from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.managed import ActivationRefused
from rehab_node_base.node import RehabNode
from rehab_node_base.polled import PolledSubscription
from rehab_node_base.process import run_node
from rehab_node_base.run_log import publish_latched
from rehab_plant.plant_run import PlantRun

NODE_NAME = 'plant'


class PlantNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.started = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.run = PlantRun(cfg, self.clock_mode)
        self.safety_side = self.run
        self.velocity_sensor = cfg.run.mode != 'output_feedback'
        self.wrench_first = cfg.run.mode == 'model_based'   # the law needs it
        # /clock every n ticks: 1 (default) for a recorder; bringup sets 50 without one,
        # as Gazebo publishes /clock at a publish_rate below its step rate.
        self.clock_every = self.rt.clock_period_ticks
        self._loop_thread: threading.Thread | None = None

        qos = topics.data_qos(self.clock_mode)
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, qos)
        self.pub_wrench = self.create_publisher(WrenchStamped, topics.WRENCH, qos)
        self.pub_clock = (self.create_publisher(Clock, topics.CLOCK, topics.QOS_CLOCK)
                          if self.clock_mode == 'sim' else None)
        # the readers of the topics we write (none named: the sensor topic, by one)
        self.start_readers = {t: n for t, n in self.readiness.expected_readers.items()
                              if any(p.topic_name == t for p in self.publishers)} \
            or {topics.JOINT_STATES: 1}
        # Lockstep: the executor delivers commands (each answer moves time on).  Wall
        # clock: the loop thread takes them at each tick (PolledSubscription), so a
        # flood of bad commands wakes no executor and cannot queue up the good ones.
        self.command_reader = None
        if self.clock_mode == 'sim':
            self.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command,
                                     qos, raw=self.fast_path, counted_by_callback=True)
        else:
            self.counts.received.setdefault(topics.COMMANDS, 0)
            self.command_reader = PolledSubscription(self, Float64MultiArray, topics.COMMANDS,
                                                     topics.QOS_COMMAND_READER)
        self.watch.watch(topics.COMMANDS)
        self.pub_run_info = self.create_publisher(String, topics.RUN_INFO, topics.QOS_LATCHED)
        self.offer_estop()
        self.get_logger().info(
            f'{cfg.run.mode} / {cfg.run.scenario}, {cfg.ticks} ticks, clock {self.clock_mode}, '
            f'velocity sensor {"on" if self.velocity_sensor else "off"}')

    def activate(self) -> None:
        """Time starts, once our writers see their readers (the other nodes are active
        by now: bringup activates the plant last).  Before that, commands are only
        counted (the wall loop is not running).  Time runs once per process."""
        if self.started:
            raise ActivationRefused('time ran already in this process; start a new run')
        self.readiness.when_connected(self.start_readers, {}, self.start_time, every=(
            self.take_commands if self.command_reader is not None else None))

    def deactivate(self) -> None:
        """The category-1 stop: the arm is braked to rest and held, to the end of the
        run, whatever commands come (docs/guides/safety.md)."""
        self.run.guard.latch_stop('plant deactivated (lifecycle)', self.run.plant.t_s)
        self.diagnostics.force_update()

    # ------------------------------------------------------------------ start
    def start_time(self) -> None:
        self.started = True
        self.get_logger().info('graph connected; time starts')
        self.run.mark_start()
        if self.clock_mode == 'sim':
            self.publish_sample()
        else:
            self._loop_thread = threading.Thread(target=self.wall_loop, daemon=True)
            self._loop_thread.start()

    # ------------------------------------------------------------- sensors out
    def publish_sample(self) -> None:
        """Sample tick k and publish it, stamped with its nominal sampling instant."""
        stamp, m, true_q, true_dq = self.run.next_sample()
        if self.run.new_watchdog_trip():                     # wall clock only
            self.get_logger().error(f'no fresh command for more than '
                                    f'{self.run.guard.timeout_ticks} ticks: the plant stops '
                                    f'the arm by itself')
        if self.wrench_first:                    # on the critical path (model-based law)
            self.pub_wrench.publish(topics.wrench_msg(stamp, m.force_n))
        self.pub_state.publish(self.wire.state_out(
            stamp, m.position_rad, m.velocity_radps if self.velocity_sensor else None))
        # The rest only where someone listens (a matched reader: recorder, reference).
        if self.pub_clock is not None and (self.run.tick % self.clock_every == 0) \
                and self.pub_clock.get_subscription_count():
            self.pub_clock.publish(Clock(clock=topics.ns_to_stamp(stamp)))
        if not self.wrench_first and self.pub_wrench.get_subscription_count():
            self.pub_wrench.publish(topics.wrench_msg(stamp, m.force_n))
        if self.pub_truth.get_subscription_count():         # effort: for bags
            self.pub_truth.publish(topics.joint_state_msg(
                stamp, true_q, true_dq, self.cfg.robot.joint_names,
                effort_nm=self.run.last_applied_nm()))

    # ------------------------------------------------------------ commands in
    def take_commands(self) -> None:
        """Wall clock: every command waiting in the reader, oldest first."""
        while (taken := self.command_reader.take()) is not None:
            self.on_command(*taken)

    def on_command(self, msg: Float64MultiArray | bytes, arrival: int | None = None) -> None:
        """``arrival``: when the middleware received it [ns] (now if not given)."""
        arrival = time.time_ns() if arrival is None else arrival
        self.counts.received[topics.COMMANDS] += 1
        try:
            torque, stamp = self.wire.decode_command(msg)
        except RehabError as err:
            self.counts.reject(topics.COMMANDS, err)
            return
        if self.run.take_command(torque, stamp, arrival):    # lockstep: time moved on
            if self.run.done:
                self.finish()
            else:
                self.publish_sample()

    # ------------------------------------------------------------ wall clock
    def wall_loop(self) -> None:
        try:
            self.run.run_wall(self.publish_sample, lambda: self.finished,
                              take_commands=self.take_commands)
        except Exception:
            # A signal shuts the context down under this thread: that is the end of
            # the run, not a crash (no traceback).  Anything else is a real error.
            if self.context.ok():
                raise
        finally:
            self.finish()

    # ------------------------------------------------------------------- end
    def finish(self) -> None:
        if self.run.mark_end():
            self.get_logger().info(f'run complete: {self.run.tick} ticks')
        self.finished = True

    def diagnostic_values(self) -> dict:
        return self.run.diagnostics()

    def write_results(self) -> None:
        self.finished = True             # stops the wall-clock loop at its next tick
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=2.0)
        if self.command_reader is not None and not (self._loop_thread
                                                    and self._loop_thread.is_alive()):
            self.command_reader.destroy()     # no thread takes from it any more
        stats = self.run.stats()
        self.write_log(self.run.log, stats)
        publish_latched(self.pub_run_info, self.get_logger(), json.dumps(
            {**stats, 'rejected': self.counts.rejected, 'counters': self.counts.counters},
            default=float))


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
