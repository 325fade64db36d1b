"""The MuJoCo arm's driver node: the driver contract over ROS 2, for the MuJoCo plant.

Runs under the node name ``plant`` (it takes the simulated plant's place in the graph
and its parameter section: ``bringup.py --plant mujoco``).  Publishes /joint_states
(positions; velocities only with a velocity sensor, i.e. in the model-based and
state-feedback modes), the handle force sensor's /interaction_wrench and the
simulator's /plant/ground_truth (only while read), /clock with the sim clock, and
/rehab/run_info at the end; consumes /effort_controller/commands as ros2_control's
JointGroupEffortController named ``effort_controller`` would.  QoS and stamps are the
contract's (rehab_msgs_py.topics).  The run itself (clamp, own stop, watchdog, limits,
lockstep matching, the absolute wall schedule, the log) is
rehab_mujoco.driver_run; the e-stop topic, ``~/reset_estop`` and its latch, and the
second-publisher check come from the node base.

    python -m rehab_mujoco.driver_node --ros-args --params-file config/rehab.yaml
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
from rehab_mujoco.driver_run import MujocoDriverRun
from rehab_node_base.managed import ActivationRefused
from rehab_node_base.node import RehabNode
from rehab_node_base.polled import PolledSubscription
from rehab_node_base.process import run_node
from rehab_node_base.run_log import publish_latched

NODE_NAME = 'plant'       # the driver stands where the simulated plant stands


class MujocoDriverNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.started = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.run = MujocoDriverRun(cfg, self.clock_mode)
        self.safety_side = self.run
        self.velocity_sensor = cfg.run.mode != 'output_feedback'
        self.wrench_first = cfg.run.mode == 'model_based'   # the law needs it
        self.finished = False
        self.clock_every = self.rt.clock_period_ticks
        self._loop_thread: threading.Thread | None = None
        qos = topics.data_qos(self.clock_mode)
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, qos)
        self.pub_wrench = self.create_publisher(WrenchStamped, topics.WRENCH, qos)
        self.pub_clock = (self.create_publisher(Clock, topics.CLOCK, topics.QOS_CLOCK)
                          if self.clock_mode == 'sim' else None)
        self.start_readers = {t: n for t, n in self.readiness.expected_readers.items()
                              if any(p.topic_name == t for p in self.publishers)} \
            or {topics.JOINT_STATES: 1}
        self.command_reader = None
        if self.clock_mode == 'sim':     # each answer moves time on, in the executor
            self.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command,
                                     qos, raw=self.fast_path, counted_by_callback=True)
        else:                            # the loop thread takes them at each tick
            self.counts.received.setdefault(topics.COMMANDS, 0)
            self.command_reader = PolledSubscription(self, Float64MultiArray, topics.COMMANDS,
                                                     topics.QOS_COMMAND_READER)
        self.watch.watch(topics.COMMANDS)
        self.pub_run_info = self.create_publisher(String, topics.RUN_INFO, topics.QOS_LATCHED)
        self.offer_estop()
        self.get_logger().info(
            f'MuJoCo arm, effects {cfg.plant.mujoco.effects}: {cfg.run.mode} / '
            f'{cfg.run.scenario}, {cfg.ticks} ticks, clock {self.clock_mode}')

    def activate(self) -> None:
        """As the simulated plant's (rehab_plant.node)."""
        if self.started:
            raise ActivationRefused('time ran already in this process; start a new run')
        self.readiness.when_connected(self.start_readers, {}, self.start_time, every=(
            self.take_commands if self.command_reader is not None else None))

    def deactivate(self) -> None:
        self.run.guard.latch('driver deactivated (lifecycle)', self.run.plant.t_s)
        self.diagnostics.force_update()

    def start_time(self) -> None:
        self.started = True
        self.get_logger().info('graph connected; time starts')
        self.run.mark_start()
        if self.clock_mode == 'sim':
            self.publish_sample()
        else:
            self._loop_thread = threading.Thread(target=self.wall_loop, daemon=True)
            self._loop_thread.start()

    def publish_sample(self) -> None:
        """Sample tick k and publish it, stamped with its nominal sampling instant."""
        stamp, position, velocity, force = self.run.next_sample()
        if self.wrench_first:
            self.pub_wrench.publish(topics.wrench_msg(stamp, force))
        self.pub_state.publish(self.wire.state_out(
            stamp, position, velocity if self.velocity_sensor else None))
        if self.pub_clock is not None and self.run.tick % self.clock_every == 0 \
                and self.pub_clock.get_subscription_count():
            self.pub_clock.publish(Clock(clock=topics.ns_to_stamp(stamp)))
        if not self.wrench_first and self.pub_wrench.get_subscription_count():
            self.pub_wrench.publish(topics.wrench_msg(stamp, force))
        if self.pub_truth.get_subscription_count():
            self.pub_truth.publish(topics.joint_state_msg(
                stamp, self.run.plant.position_rad, self.run.plant.velocity_radps,
                self.cfg.robot.joint_names, effort_nm=self.run.last_applied_nm()))

    def take_commands(self) -> None:
        while (taken := self.command_reader.take()) is not None:
            self.on_command(*taken)

    def on_command(self, msg: Float64MultiArray | bytes, arrival: int | None = None) -> None:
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

    def wall_loop(self) -> None:
        try:
            self.run.run_wall(self.publish_sample, lambda: self.finished,
                              take_commands=self.take_commands)
        except Exception:
            if self.context.ok():        # a signal shut the context down: the end
                raise
        finally:
            self.finish()

    def finish(self) -> None:
        if self.run.mark_end():
            self.get_logger().info(f'run complete: {self.run.tick} ticks')
        self.finished = True

    def diagnostic_values(self) -> dict:
        return self.run.diagnostics()

    def write_results(self) -> None:
        self.finished = True
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=2.0)
        if self.command_reader is not None and not (self._loop_thread
                                                    and self._loop_thread.is_alive()):
            self.command_reader.destroy()
        stats = self.run.stats()
        self.write_log(self.run.log, stats)
        publish_latched(self.pub_run_info, self.get_logger(), json.dumps(
            {**stats, 'rejected': self.counts.rejected, 'counters': self.counts.counters},
            default=float))


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, MujocoDriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
