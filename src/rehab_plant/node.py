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
from std_msgs.msg import Bool, Float64MultiArray, String

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode, RunningStats, run_node
from rehab_plant.actuation import ActuationDelay
from rehab_plant.command_guard import CommandGuard
from rehab_plant.plant import SimulatedPlant, apply

NODE_NAME = 'plant'


class PlantNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        cfg = self.cfg
        self.plant = SimulatedPlant.from_config(cfg)
        self.guard = CommandGuard(cfg.safety)
        self.last_command_tick = -1     # tick at which the newest command arrived
        self.delay = ActuationDelay.from_config(cfg)
        self.velocity_sensor = cfg.run.mode != 'output_feedback'
        self.uses_wrench_first = cfg.run.mode == 'model_based'   # the law needs it
        self.ticks = cfg.ticks
        self.finished = False
        self.expected_ready = set(str(self.runtime.get('expect_ready', '')).split(',')) - {''}
        self.ready_nodes: set[str] = set()
        self.started = False
        self.start_perf = self.end_perf = None

        qos = topics.data_qos(self.clock_mode)
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, qos)
        self.pub_wrench = self.create_publisher(WrenchStamped, topics.WRENCH, qos)
        self.pub_clock = (self.create_publisher(Clock, topics.CLOCK, topics.QOS_CLOCK)
                          if self.clock_mode == 'sim' else None)
        self.create_subscription(Float64MultiArray, topics.COMMANDS, self.on_command, qos)
        self.create_subscription(String, topics.READY, self.on_ready, topics.QOS_LATCHED)
        self.pub_run_info = self.create_publisher(String, topics.RUN_INFO, topics.QOS_LATCHED)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, topics.QOS_LATCHED)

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
        self.samples_published = 0
        self.samples_skipped = 0
        # the newest valid command: (torque, sample stamp or None, arrival ns)
        self._command_lock = threading.Lock()
        self._latest_command = (np.zeros(2), None, 0)
        self._awaiting_stamp: int | None = None
        self._loop_thread: threading.Thread | None = None
        self.wall_origin_ns = 0
        self.get_logger().info(
            f'{cfg.run.mode} / {cfg.run.scenario}, {self.ticks} ticks, clock {self.clock_mode}, '
            f'velocity sensor {"on" if self.velocity_sensor else "off"}; waiting for '
            f'{sorted(self.expected_ready) or "nobody"}')
        # Time starts once every expected node said it is connected (bringup) or, run
        # alone as a reference driver, once someone listens to /joint_states.
        self._start_timer = self.create_timer(0.02, self._try_start, clock=self.steady)

    # ------------------------------------------------------------------ start
    def on_ready(self, msg) -> None:
        self.ready_nodes.add(msg.data)
        self._try_start()

    def _required_subscribers(self) -> dict[str, int]:
        """Readers our own writers must see before sample 0 goes out.

        Discovery is asymmetric: a node can see our publisher (and say it is ready)
        before our writer has matched its reader, and a volatile sample sent then
        would never reach it, stalling the lockstep.  So count every expected reader.
        """
        readers = {'reference', 'observer', 'recorder'} & self.expected_ready
        if self.velocity_sensor and 'controller' in self.expected_ready:
            readers.add('controller')       # model-based, state feedback read /joint_states
        required = {topics.JOINT_STATES: max(1, len(readers))}
        if self.uses_wrench_first and 'controller' in self.expected_ready:
            required[topics.WRENCH] = 1 + ('recorder' in self.expected_ready)
        return required

    def _try_start(self) -> None:
        if not self.started and self.expected_ready <= self.ready_nodes and all(
                self.count_subscribers(t) >= n for t, n in self._required_subscribers().items()):
            self._start_timer.cancel()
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
        """t_k on the schedule grid: sim time k dt, or wall start + k dt.

        A real-time driver stamps a sample with its nominal sampling instant; the
        actual wake-up jitter is measured separately (period_ms).
        """
        if self.clock_mode == 'sim':
            return k * self.dt_ns
        return self.wall_origin_ns + k * self.dt_ns

    def publish_sample(self, publish: bool = True) -> None:
        """Sample tick k (logging the true state) and, normally, publish it."""
        k = self.plant.tick
        stamp = self.stamp_for_tick(k)
        true_q, true_dq = self.plant.position_rad, self.plant.velocity_radps
        m = self.plant.sample()
        self.log['t_s'][k] = m.t_s
        self.log['position_rad'][k] = true_q
        self.log['velocity_radps'][k] = true_dq
        self.log['force_n'][k] = m.force_n
        if not publish:
            return
        self.samples_published += 1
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
        torque = self.guard.clamp(torque)      # our own limit, whatever was sent
        if self.clock_mode == 'wall':
            with self._command_lock:
                self._latest_command = (torque, stamp, arrival)
                self.last_command_tick = self.plant.tick
            if stamp is not None:
                latency_ms = (arrival - stamp) * 1e-6
                self.latency.add(latency_ms)
                k = topics.tick_from_ns(stamp, self.wall_origin_ns, self.dt_ns)
                if 0 <= k < self.ticks:
                    self.log['command_latency_ms'][k] = latency_ms
            return
        # lockstep: only the answer to the sample we are waiting for moves time on
        if self._awaiting_stamp is None or (stamp is not None and stamp != self._awaiting_stamp):
            self.stale_commands += 1
            return
        self._awaiting_stamp = None
        k = self.plant.tick
        torque = self.guard.torque_to_apply(torque, 0)   # e-stop still wins in lockstep
        self.log['applied_torque_nm'][k] = torque
        apply(self.plant, self.delay, torque)
        if self.plant.tick >= self.ticks:
            self.finish()
        else:
            self.publish_sample()

    def on_estop(self, msg: Bool) -> None:
        if msg.data and not self.guard.estop:
            self.get_logger().error('EMERGENCY STOP: applying 0 N m until reset')
        elif not msg.data and self.guard.estop:
            self.get_logger().warning('emergency stop reset')
        self.guard.estop = bool(msg.data)

    # ------------------------------------------------------------ wall clock
    def wall_loop(self) -> None:
        """Absolute schedule: tick k is due at origin + k dt, whatever happened before.

        The simulated physics never falls behind the wall clock: if the loop wakes
        late, the ticks it missed are still integrated (with the held command) but
        their samples are not published, like a sensor frame lost on a bus.
        """
        dt_ns = self.dt_ns
        late_ns = dt_ns // 2          # a sample more than half a period late is a miss
        origin = time.monotonic_ns()
        self.wall_origin_ns = time.time_ns()
        last_wake = None
        try:
            self.publish_sample()
            while self.plant.tick < self.ticks - 1 and not self.finished:
                due = origin + (self.plant.tick + 1) * dt_ns
                now = time.monotonic_ns()
                if due > now:
                    time.sleep((due - now) * 1e-9)
                wake = time.monotonic_ns()
                if last_wake is not None:
                    self.period.add((wake - last_wake) * 1e-6)
                    self.log['period_ms'][min(self.plant.tick + 1, self.ticks - 1)] = \
                        self.period.last
                last_wake = wake
                slot = min((wake - origin) // dt_ns, self.ticks - 1)
                if wake - due > late_ns:
                    self.deadline_misses += 1
                while self.plant.tick < slot:            # integrate up to the current slot
                    self._apply_latest()
                    if self.plant.tick < slot:
                        self.samples_skipped += 1
                        self.publish_sample(publish=False)
                self.publish_sample()
            self._apply_latest()
        finally:
            self.finish()

    def _apply_latest(self) -> None:
        """Zero-order hold of the newest command, unless stale or e-stopped."""
        with self._command_lock:
            latest, last_tick = self._latest_command[0], self.last_command_tick
        age = self.plant.tick - last_tick if last_tick >= 0 else 0
        torque = self.guard.torque_to_apply(latest, age)
        if self.guard.watchdog_ticks == 1 and age > self.guard.timeout_ticks:
            self.get_logger().error(f'no fresh command for {age} ticks: applying 0 N m')
        self.log['applied_torque_nm'][self.plant.tick] = torque
        apply(self.plant, self.delay, torque)

    # ------------------------------------------------------------------- end
    def finish(self) -> None:
        if not self.finished:
            self.end_perf = time.perf_counter()
            self.get_logger().info(f'run complete: {self.plant.tick} ticks')
        self.finished = True

    def diagnostic_values(self) -> dict:
        values = {'tick': self.plant.tick, 'commands_received': self.commands_received,
                  'samples_skipped': self.samples_skipped, 'estop': self.guard.estop,
                  'command_watchdog_ticks': self.guard.watchdog_ticks,
                  'clamped_commands': self.guard.clamped_commands,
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
            'period_within_1_5ms': self.period.fraction_within(0.5, 1.5),
            'samples_published': self.samples_published, 'samples_skipped': self.samples_skipped,
            'command_watchdog_ticks': self.guard.watchdog_ticks,
            'command_watchdog_trips': self.guard.watchdog_trips,
            'estop_ticks': self.guard.estop_ticks, 'clamped_commands': self.guard.clamped_commands,
            'latency_ms': self.latency.summary(), 'clock': self.clock_mode,
            'completed': bool(completed >= self.ticks), 'run_wall_s': run_wall_s,
        }

    def on_shutdown(self) -> None:
        self.finished = True             # stops the wall-clock loop at its next tick
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=2.0)
        stats = self.run_stats()
        self.write_log(self.log, stats)
        # Latched, and we wait for the acks, so a recorder has it in the bag.  After a
        # signal rclpy has already shut the context down and nothing can be sent.
        try:
            self.pub_run_info.publish(String(data=json.dumps(
                {**stats, 'rejected': self.rejected, 'counters': self.counters},
                default=float)))
            self.pub_run_info.wait_for_all_acked(Duration(seconds=1.0))
        except Exception as err:  # rclpy raises RCLError subclasses here
            self.get_logger().warning(f'/rehab/run_info not sent: {err}')


def main(args=None) -> int:
    return run_node(NODE_NAME, PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
