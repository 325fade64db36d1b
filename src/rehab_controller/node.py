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

from rehab_controller.controller import build_controller, control
from rehab_controller.input_sync import InputSync
from rehab_controller.safety import build_safety
from rehab_controller.step_log import ControllerLog, status_values
from rehab_msgs_py import topics
from rehab_msgs_py.errors import ImplausibleSampleError, RehabError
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
        self.safety = build_safety(cfg.safety, cfg.robot)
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
        self.state_gate = self.checks.stamp_gate(self.state_topic)
        # the sensor's own topic is checked in the graph too: in output feedback the
        # observer is our reader of it, but a rogue there feeds our estimate
        self.watch.watch(self.state_topic)
        self.watch.watch(topics.JOINT_STATES)
        # positions within reach of the last accepted one; the observer's output is
        # gated already (its input), the sensor's own samples are gated here
        self.plausible = (self.checks.plausibility_gate(self.state_topic)
                          if self.state_topic == topics.JOINT_STATES else None)
        # with the wall clock, a second publisher on a measurement topic hands the arm
        # over to the driver's own stop (SafetyMonitor.second_publisher); in lockstep
        # nothing moves without our command, so the stop is ours
        self.hand_over = self.clock_mode == 'wall'
        self.handed_over = False
        subs = {topics.REFERENCE: 1}
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference, qos,
                                 raw=self.fast_path)
        if self.rt.chain_state and self.mode == 'output_feedback':
            self.chain_input = (self.state_topic, self.take_state)   # see run_nodes
        else:
            self.create_subscription(JointState, self.state_topic, self.on_state,
                                     topics.state_reader_qos(self.clock_mode),
                                     raw=self.fast_path, counted_by_callback=True)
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
            self.create_timer(period_s, self.check_watchdog, clock=self.steady)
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
        if self.cfg.safety.stop.category == 0:
            self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))

    # ---------------------------------------------------------------- inputs
    def on_reference(self, msg: JointTrajectory | bytes) -> None:
        try:
            horizon = self.wire.decode_reference(msg)
        except RehabError as err:
            self.counts.reject(topics.REFERENCE, err)
            return
        for stamp_ns, k, inputs in self.sync.add_reference(*horizon):
            self.step(stamp_ns, k, inputs)

    def on_state(self, msg: JointState | bytes) -> None:
        self.counts.received[self.state_topic] += 1        # a DDS delivery
        self.take_state(msg)

    def take_state(self, msg: JointState | bytes) -> None:
        """A state sample, delivered or handed over by the observer (chained)."""
        topic = self.state_topic
        received_ns = time.monotonic_ns()
        try:
            sample = self.wire.decode_state(msg, topic, need_velocity=True)
            if self.plausible is not None:     # the sensor's own positions and velocity
                self.plausible.check(sample.position_rad, sample.stamp_ns, received_ns)
                self.plausible.check_velocity(sample.velocity_radps, sample.stamp_ns,
                                              received_ns)
            self.state_gate.check(sample.stamp_ns, self.gate_now_ns(self.state_gate))
        except ImplausibleSampleError as err:
            self.checks.reject_implausible(topic, err)
            return
        except RehabError as err:
            self.counts.reject(topic, err)
            return
        if self.plausible is not None:
            self.plausible.accept(sample.position_rad, sample.stamp_ns, received_ns)
            if self.checks.withhold_in_doubt(self.plausible, received_ns):
                return
        for step_stamp, k, inputs in self.sync.add(sample.stamp_ns, 'state', sample):
            self.step(step_stamp, k, inputs)

    def on_wrench(self, msg: WrenchStamped) -> None:
        try:
            stamp_ns, force_n = topics.decode_wrench(msg)
        except RehabError as err:
            self.counts.reject(topics.WRENCH, err)
            return
        for step_stamp, k, inputs in self.sync.add(stamp_ns, 'wrench', force_n):
            self.step(step_stamp, k, inputs)

    # ------------------------------------------------------------------ step
    def step(self, stamp_ns: int, k: int, inputs: dict) -> None:
        start = time.perf_counter()
        dt_s = self.cfg.dt_s
        ref, state = inputs['reference'], inputs['state']
        t_s = topics.tick_time_s(k, dt_s)
        if self.safety.measurement_received(time.monotonic_ns()):
            self.get_logger().info('fresh measurements again; control resumes')
        result = control(self.controller, self.safety, t_s, ref, state.position_rad,
                         state.velocity_radps, inputs.get('wrench'), dt_s)
        if result.fault is not None and result.law is None and self.safety.active_stop:
            self.log_throttled('safe stop', lambda: f'safe stop ({self.safety.stop.phase}): '
                               f'{result.fault}', level='error')
        if self.hand_over and self.safety.measurement_doubt is not None:
            self.stop_commanding()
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
            self.stop_commanding()         # now, not at the next sample (which may not come)

    def stop_commanding(self) -> None:
        """The measurement is in doubt: whatever we compute may be steered by a rogue
        sample, so we send nothing more (category 0: 0 N m); the driver's command
        watchdog then stops the arm on its own sensors, the authority from now on."""
        if self.cfg.safety.stop.category == 0:
            self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))
        if not self.handed_over:
            self.handed_over = True
            self.get_logger().error(f'measurement in doubt ({self.safety.measurement_doubt}): '
                                    f'no more commands; the driver stops the arm on its '
                                    f'own sensors')

    def event_time_s(self) -> float:
        return self.safety.last_t_s

    def on_estop_engaged(self) -> None:
        if self.cfg.safety.stop.category == 0:
            self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))
        # category 1: the next step (within a tick) sends the controlled stop

    def check_watchdog(self) -> None:
        """No fresh measurement for measurement_timeout_ticks.

        Category 0: command 0 N m.  Category 1: without measurements we cannot brake,
        so we stop commanding; the driver's command watchdog then runs its own
        controlled stop on its own sensors (the driver contract).  Control resumes
        by itself once fresh measurements arrive (README, "Resume policy").
        """
        # Within a timeout of the run's last tick the plant is ending (its last samples
        # may be lost as its process exits): silence then is the end, not a fault.
        timeout = self.cfg.safety.measurement_timeout_ticks
        if self.log.last_tick >= self.cfg.ticks - 1 - timeout:
            return
        stale = self.safety.check_measurement(time.monotonic_ns(), self.dt_ns)
        if stale is None:
            return
        zero = self.cfg.safety.stop.category == 0
        if stale[1]:
            self.get_logger().error(f'no fresh measurement for {stale[0]} ticks: ' + (
                'commanding 0 N m' if zero else 'no more commands; the driver stops the arm'))
        if zero:
            self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))

    # ------------------------------------------------------------ reporting
    def _stats(self) -> dict:
        return {'steps': self.log.steps, 'handed_over': self.handed_over,
                'saturated_ticks': self.controller.saturated_ticks,
                'faulted_ticks': self.controller.faulted_ticks, **self.safety.report()}

    def diagnostic_values(self) -> dict:
        stats = self._stats()
        del stats['safety_events']
        values = {**stats, 'z1_norm': f'{self.log.last_z1_norm:.3e}',
                  'estop': self.safety.estop, 'safe_stop': self.safety.safe_stop_reason or ''}
        s = self.latency_ms.summary()
        if s['count']:
            values['latency_ms.p99'] = f"{s['p99']:.3f}"
        return values

    def write_results(self) -> None:
        self.write_log(self.log.arrays, {**self._stats(), 'latency_ms': self.latency_ms.summary(),
                                         'compute_us': self.compute_us.summary()})


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
