"""Controller node: the adaptive NN (or model-based) law as a ROS 2 node.

Inputs, paired by header stamp (the sample time t_k) in rehab_controller.input_sync:
/observer/joint_states in output feedback, /joint_states (with velocity) otherwise;
/interaction_wrench for the model-based law; the reference point of tick k from the
/reference horizon (re-sent ahead of time, off the per-tick path).  A complete set
runs one control step (the same ``control()`` as the offline loop) and publishes
/effort_controller/commands (the stamp rides in the layout label, see
rehab_msgs_py.topics.command_msg) and /controller/status.

Run alone:  python -m rehab_controller.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import time
from typing import NoReturn

from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.command_stops import CommandStops
from rehab_controller.controller import build_controller, control
from rehab_controller.input_sync import InputSync
from rehab_controller.safety import build_safety
from rehab_controller.state_input import StateInput
from rehab_controller.step_log import ControllerLog, diagnostic_values, status_values
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode, RunningStats
from rehab_node_base.process import run_node

NODE_NAME = 'controller'


class ControllerNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.active = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.mode = cfg.run.mode
        self.controller = build_controller(cfg)
        self.safety = build_safety(cfg.safety, cfg.robot, cfg.dt_s)
        needs = {'state'} | ({'wrench'} if self.mode == 'model_based' else set())
        self.sync = InputSync(needs, lockstep=self.clock_mode == 'sim', dt_ns=self.dt_ns,
                              counters=self.counts.counters)
        self.latency_ms = RunningStats()   # sample stamp -> command publish (wall clock)
        self.compute_us = RunningStats(limit=100_000.0, resolution=1.0)   # us
        self.log = ControllerLog(cfg.ticks)

        qos = topics.data_qos(self.clock_mode)
        self.pub_cmd = self.create_publisher(Float64MultiArray, topics.COMMANDS, qos)
        self.pub_status = self.create_publisher(JointState, topics.CONTROLLER_STATUS, qos)
        self.state_topic = (topics.OBSERVER_STATES if self.mode == 'output_feedback'
                            else topics.JOINT_STATES)
        self.state_input = StateInput(self, self.state_topic, topics.JOINT_STATES)
        # the sensor's own topic is checked in the graph too: in output feedback the
        # observer is our reader of it, but a rogue there feeds our estimate
        self.watch.watch(self.state_topic)
        self.watch.watch(topics.JOINT_STATES)
        # with the wall clock, a second publisher on a measurement topic hands the arm
        # over to the driver's own stop (SafetyMonitor.second_publisher); in lockstep
        # nothing moves without our command, so the stop is ours
        self.hand_over = self.clock_mode == 'wall'
        self.stops = CommandStops(cfg, self.safety, self.pub_cmd, self.get_logger(), self.dt_ns)
        subs = {topics.REFERENCE: 1}
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference, qos,
                                 raw=True)
        self.create_subscription(JointState, self.state_topic, self.on_state,
                                 topics.state_reader_qos(self.clock_mode),
                                 raw=True, counted_by_callback=True)
        subs[self.state_topic] = 1
        if self.mode == 'model_based':
            self.create_subscription(WrenchStamped, topics.WRENCH, self.on_wrench, qos)
            subs[topics.WRENCH] = 1
        self.needs = subs
        self.safety_side = self.safety
        self.offer_estop()
        if self.clock_mode == 'wall':
            # In sim time the simulator owns time: a stalled plant cannot move a robot.
            period_s = max(cfg.safety.measurement_timeout_ticks * cfg.dt_s / 4.0, 0.001)
            self.create_timer(period_s, lambda: self.stops.check_watchdog(self.log.last_tick),
                              clock=self.steady)
        self.get_logger().info(f'{self.mode} law, gains {cfg.run.gains}: '
                               f'k1 {cfg.gain_set.k1.tolist()} k2 {cfg.gain_set.k2.tolist()}')

    def activate(self) -> None:
        self.readiness.when_connected({topics.COMMANDS: 1}, self.needs, self._run)

    def _run(self) -> None:
        self.active = True

    def deactivate(self) -> None:
        """No more commands: the driver's command watchdog stops the arm on its own
        sensors (the driver contract), as at a measurement timeout."""
        self.active = False
        self.stops.zero()

    # ---------------------------------------------------------------- inputs
    def on_reference(self, msg: bytes) -> None:
        try:
            horizon = self.wire.decode_reference(msg)
        except RehabError as err:
            self.counts.reject(topics.REFERENCE, err)
            return
        self.steps(self.sync.add_reference(*horizon))

    def on_state(self, msg: bytes) -> None:
        """A state sample: the observer's estimate or the sensor's, raw CDR."""
        self.counts.received[self.state_topic] += 1
        sample = self.state_input.take(msg)
        if sample is None:
            return
        self.steps(self.sync.add(sample.stamp_ns, 'state', sample))

    def on_wrench(self, msg: WrenchStamped) -> None:
        try:
            stamp_ns, force_n = topics.decode_wrench(msg)
        except RehabError as err:
            self.counts.reject(topics.WRENCH, err)
            return
        self.steps(self.sync.add(stamp_ns, 'wrench', force_n))

    # ------------------------------------------------------------------ step
    def steps(self, ready) -> None:
        """Every (stamp, tick, inputs) set that is complete now (InputSync)."""
        for stamp_ns, k, inputs in ready:
            self.step(stamp_ns, k, inputs)

    def step(self, stamp_ns: int, k: int, inputs: dict) -> None:
        start = time.perf_counter()
        dt_s = self.cfg.dt_s
        ref, state = inputs['reference'], inputs['state']
        t_s = topics.tick_time_s(k, dt_s)
        wall = self.clock_mode == 'wall'    # the re-entry's lateness check needs it
        if self.safety.measurement_received(time.monotonic_ns(), stamp_ns if wall else None):
            self.get_logger().info('fresh measurements again; control resumes')
        result = control(self.controller, self.safety, t_s, ref, state.position_rad,
                         state.velocity_radps, inputs.get('wrench'), dt_s)
        if result.fault is not None and result.law is None and self.safety.active_stop:
            self.log_throttled('safe stop', lambda: f'safe stop ({self.safety.stop.phase}): '
                               f'{result.fault}', level='error')
        if self.hand_over and self.safety.measurement_doubt is not None:
            self.stops.hand_over()
        elif self.active:
            self.pub_cmd.publish(self.wire.command_out(result.torque_nm, stamp_ns))
        if self.clock_mode == 'wall':
            self.latency_ms.add((time.time_ns() - stamp_ns) * 1e-6)
        if self.pub_status.get_subscription_count():     # only where someone listens
            self.pub_status.publish(topics.status_msg(
                status_values(t_s, state.velocity_radps, result), stamp_ns))
        self.log.record(k, ref, state.position_rad, state.velocity_radps, result)
        self.compute_us.add((time.perf_counter() - start) * 1e6)

    # ------------------------------------------------------------ safety
    def on_second_publisher(self, topic: str, names: list[str]) -> None:
        super().on_second_publisher(topic, names)
        if self.hand_over and self.safety.measurement_doubt is not None:
            self.stops.hand_over()      # now, not at the next sample (which may not come)

    def event_time_s(self) -> float:
        return self.safety.last_t_s

    def on_estop_engaged(self) -> None:
        self.stops.zero()

    # ------------------------------------------------------------ reporting
    def diagnostic_values(self) -> dict:
        return diagnostic_values(self._stats(), self.log, self.safety, self.latency_ms)

    def _stats(self) -> dict:
        return {'steps': self.log.steps, 'handed_over': self.stops.handed_over,
                'saturated_ticks': self.controller.saturated_ticks,
                'faulted_ticks': self.controller.faulted_ticks, **self.safety.report()}

    def write_results(self) -> None:
        self.write_log(self.log.arrays, {**self._stats(), 'latency_ms': self.latency_ms.summary(),
                                         'compute_us': self.compute_us.summary()})


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
