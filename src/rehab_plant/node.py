"""Simulated plant node: the reference implementation of the hardware-driver contract.

Publishes /joint_states (positions; velocities only with a velocity sensor, i.e.
in the model-based and state-feedback modes), /interaction_wrench, the simulator's
/plant/ground_truth and, with the sim clock, /clock.  Consumes
/effort_controller/commands exactly as ros2_control's JointGroupEffortController
named ``effort_controller`` would.

Clocks (``runtime.clock``):

* ``sim``: deterministic lockstep.  Tick k: publish /clock = t_k and the sample, wait
  for the command computed from *that* sample (matched by the stamp the controller
  puts in the command's layout label), apply it over [t_k, t_k+1), repeat.  The
  graph runs as fast as the messages go.
* ``wall``: an absolute 1 kHz schedule (next += dt; sleep until next), so delays
  never accumulate.  At each tick the newest command (zero-order hold) is applied
  over the interval that just ended, then the new sample is published.  Overruns,
  period jitter and sample-to-command latency are measured.

Run alone:  python -m rehab_plant.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import json
import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from rehab_controller.closed_loop import apply, build_delay, build_plant
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_msgs_py.node_common import RehabNode, RunningStats, run_node

NODE_NAME = 'plant'


class PlantNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        cfg = self.cfg
        self.plant = build_plant(cfg)
        self.delay = build_delay(cfg)
        self.velocity_sensor = cfg.run.mode != 'output_feedback'
        self.uses_wrench_first = cfg.run.mode == 'model_based'   # the law needs it
        self.ticks = cfg.ticks
        self.finished = False
        self.expected_ready = set(str(self.runtime.get('expect_ready', '')).split(',')) - {''}
        self.ready_nodes: set[str] = set()
        self.started = False
        self.start_perf = self.end_perf = None

        qos = topics.QOS_DATA
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, qos)
        self.pub_wrench = self.create_publisher(WrenchStamped, topics.WRENCH, qos)
        self.pub_clock = (self.create_publisher(Clock, topics.CLOCK, topics.QOS_CLOCK)
                          if self.clock_mode == 'sim' else None)
        self.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command, qos)
        self.create_subscription(String, topics.READY, self.on_ready, topics.QOS_LATCHED)
        self.pub_run_info = self.create_publisher(String, topics.RUN_INFO, topics.QOS_LATCHED)

        # per-tick log, filled in order
        n = self.ticks
        self.log = {
            't_s': np.full(n, np.nan), 'position_rad': np.full((n, 2), np.nan),
            'velocity_radps': np.full((n, 2), np.nan), 'force_n': np.full((n, 2), np.nan),
            'applied_torque_nm': np.full((n, 2), np.nan),
            'command_latency_ms': np.full(n, np.nan), 'period_ms': np.full(n, np.nan),
        }
        self.latency = RunningStats()
        self.period = RunningStats()
        self.deadline_misses = 0
        self.commands_received = 0
        self.stale_commands = 0
        self.tick_stamp_ns: list[int] = []
        # the newest valid command: (torque, sample stamp or None, arrival ns)
        self._command_lock = threading.Lock()
        self._latest_command = (np.zeros(2), None, 0)
        self._awaiting_stamp: int | None = None
        self._loop_thread: threading.Thread | None = None
        self.get_logger().info(
            f'{cfg.run.mode} / {cfg.run.scenario}, {self.ticks} ticks, clock {self.clock_mode}, '
            f'velocity sensor {"on" if self.velocity_sensor else "off"}; waiting for '
            f'{sorted(self.expected_ready) or "nobody"}')
        if not self.expected_ready:
            self.create_timer(0.5, self._start_once, clock=self.steady)

    # ------------------------------------------------------------------ start
    def on_ready(self, msg) -> None:
        self.ready_nodes.add(msg.data)
        if not self.started and self.expected_ready <= self.ready_nodes and \
                self.count_subscribers(topics.JOINT_STATES) >= 1:
            self._start_once()

    def _start_once(self) -> None:
        if self.started:
            return
        self.started = True
        self.start_perf = time.perf_counter()
        self.get_logger().info('graph connected; time starts')
        if self.clock_mode == 'sim':
            self.publish_sample()
        else:
            self._loop_thread = threading.Thread(target=self.wall_loop, daemon=True)
            self._loop_thread.start()

    # ------------------------------------------------------------- sensors out
    def stamp_for_tick(self, k: int) -> int:
        if self.clock_mode == 'sim':
            return k * self.dt_ns
        return time.time_ns()

    def publish_sample(self) -> None:
        k = self.plant.tick
        stamp = self.stamp_for_tick(k)
        true_q, true_dq = self.plant.position_rad, self.plant.velocity_radps
        m = self.plant.sample()
        self.log['t_s'][k] = m.t_s
        self.log['position_rad'][k] = true_q
        self.log['velocity_radps'][k] = true_dq
        self.log['force_n'][k] = m.force_n
        self.tick_stamp_ns.append(stamp)
        self._awaiting_stamp = stamp
        # The sample first: it starts the critical path (observer -> controller).
        if self.uses_wrench_first:
            self.pub_wrench.publish(topics.wrench_msg(stamp, m.force_n))
        self.pub_state.publish(topics.joint_state_msg(
            stamp, m.position_rad, m.velocity_radps if self.velocity_sensor else None))
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=topics.ns_to_stamp(stamp)))
        if not self.uses_wrench_first:
            self.pub_wrench.publish(topics.wrench_msg(stamp, m.force_n))
        self.pub_truth.publish(topics.joint_state_msg(stamp, true_q, true_dq))

    # ------------------------------------------------------------ commands in
    def on_command(self, msg: Float64MultiArray) -> None:
        arrival = time.time_ns()
        try:
            torque, stamp = topics.decode_command(msg)
        except RehabError as err:
            self.reject(topics.COMMANDS, err)
            return
        self.commands_received += 1
        if self.clock_mode == 'wall':
            with self._command_lock:
                self._latest_command = (torque, stamp, arrival)
            if stamp is not None:
                self.latency.add((arrival - stamp) * 1e-6)
            return
        # lockstep: only the answer to the sample we are waiting for moves time on
        if self._awaiting_stamp is None or (stamp is not None and stamp != self._awaiting_stamp):
            self.stale_commands += 1
            return
        self._awaiting_stamp = None
        k = self.plant.tick
        self.log['applied_torque_nm'][k] = torque
        apply(self.plant, self.delay, torque)
        if self.plant.tick >= self.ticks:
            self.finish()
        else:
            self.publish_sample()

    # ------------------------------------------------------------ wall clock
    def wall_loop(self) -> None:
        """Absolute schedule: next += dt; never accumulates delay."""
        dt_ns = self.dt_ns
        next_ns = time.monotonic_ns()
        last_wake = None
        try:
            for k in range(self.ticks):
                if k > 0:
                    with self._command_lock:
                        torque = self._latest_command[0]
                    self.log['applied_torque_nm'][k - 1] = torque
                    apply(self.plant, self.delay, torque)
                self.publish_sample()
                next_ns += dt_ns
                now = time.monotonic_ns()
                if now > next_ns:               # overran the whole period
                    self.deadline_misses += 1
                    missed = (now - next_ns) // dt_ns
                    next_ns += missed * dt_ns   # skip, do not try to catch up in a burst
                else:
                    time.sleep((next_ns - now) * 1e-9)
                wake = time.monotonic_ns()
                if last_wake is not None:
                    period_ms = (wake - last_wake) * 1e-6
                    self.period.add(period_ms)
                    self.log['period_ms'][k] = period_ms
                last_wake = wake
            with self._command_lock:
                torque = self._latest_command[0]
            self.log['applied_torque_nm'][self.ticks - 1] = torque
        finally:
            self.finish()

    # ------------------------------------------------------------------- end
    def finish(self) -> None:
        if not self.finished:
            self.end_perf = time.perf_counter()
            self.get_logger().info(f'run complete: {self.plant.tick} ticks')
        self.finished = True

    def diagnostic_values(self) -> dict:
        values = {'tick': self.plant.tick, 'commands_received': self.commands_received,
                  'stale_commands': self.stale_commands, 'deadline_misses': self.deadline_misses}
        for name, stats in (('period_ms', self.period), ('latency_ms', self.latency)):
            s = stats.summary()
            if s['count']:
                values.update({f'{name}.p50': f"{s['p50']:.3f}", f'{name}.p99': f"{s['p99']:.3f}",
                               f'{name}.max': f"{s['max']:.3f}"})
        return values

    def run_stats(self) -> dict:
        completed = self.plant.tick
        end = self.end_perf or time.perf_counter()
        run_wall_s = 0.0 if self.start_perf is None else end - self.start_perf
        return {
            'ticks_completed': int(completed), 'ticks_planned': int(self.ticks),
            'commands_received': self.commands_received, 'stale_commands': self.stale_commands,
            'deadline_misses': self.deadline_misses, 'period_ms': self.period.summary(),
            'latency_ms': self.latency.summary(), 'clock': self.clock_mode,
            'completed': bool(completed >= self.ticks), 'run_wall_s': run_wall_s,
        }

    def on_shutdown(self) -> None:
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=2.0)
        stats = self.run_stats()
        # Latched, and we wait for the acks, so a recorder has it in the bag.
        self.pub_run_info.publish(String(data=json.dumps(
            {**stats, 'rejected': self.rejected, 'counters': self.counters}, default=float)))
        self.pub_run_info.wait_for_all_acked(Duration(seconds=1.0))
        self.write_log(self.log, stats)


def main(args=None) -> int:
    return run_node(NODE_NAME, PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
