"""Controller node: the adaptive NN (or model-based) law as a ROS 2 node.

Inputs, paired by header stamp (the sample time t_k) in rehab_controller.input_sync:
/observer/joint_states in output feedback, /joint_states (with velocity) otherwise;
/interaction_wrench for the model-based law; the reference point of tick k from the
/reference horizon (re-sent ahead of time, off the per-tick path).  A complete set
runs one control step (the same ``control()`` as the offline loop) and publishes
/effort_controller/commands (the stamp rides in the layout label, see
rehab_msgs_py.topics.command_msg) and /controller/status (rehab_controller.control_tick).

Run alone:  python -m rehab_controller.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

from typing import NoReturn

from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.control_tick import ControlTick
from rehab_controller.input_sync import InputSync
from rehab_controller.state_input import StateInput
from rehab_controller.step_log import LOG_COLUMNS
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node

NODE_NAME = 'controller'


class ControllerNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.mode = cfg.run.mode
        qos = topics.data_qos(self.clock_mode)
        self.tick = ControlTick(
            cfg, self.clock_mode,
            self.create_recorded_publisher(Float64MultiArray, topics.COMMANDS, qos),
            self.create_recorded_publisher(JointState, topics.CONTROLLER_STATUS, qos), self.wire,
            self.get_logger(), self.log_throttled, self.dt_ns, self._estop_sender,
            self.run_log.tick_log(cfg.ticks, LOG_COLUMNS))
        self.safety = self.safety_side = self.tick.safety
        self.stops = self.tick.stops
        law = cfg.law
        needs = {'state'} | ({'wrench'} if law.uses_force else set())
        self.sync = InputSync(needs, lockstep=self.clock_mode == 'sim', dt_ns=self.dt_ns,
                              counters=self.counts.counters)
        self.state_topic = (topics.OBSERVER_STATES if law.uses_velocity_estimate
                            else topics.JOINT_STATES)
        self.state_input = StateInput(self, self.state_topic, topics.JOINT_STATES)
        # the sensor's own topic is checked in the graph too: in output feedback the
        # observer is our reader of it, but a rogue there feeds our estimate
        self.watch.watch(self.state_topic)
        self.watch.watch(topics.JOINT_STATES)
        subs = {topics.REFERENCE: 1}
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference, qos,
                                 raw=True)
        self.create_subscription(JointState, self.state_topic, self.on_state,
                                 topics.state_reader_qos(self.clock_mode),
                                 raw=True, counted_by_callback=True)
        subs[self.state_topic] = 1
        if law.uses_force:
            self.create_subscription(WrenchStamped, topics.WRENCH, self.on_wrench, qos)
            subs[topics.WRENCH] = 1
        self.needs = subs
        # held after an outage (the robot side, latched): a restarted controller too
        self.create_subscription(Bool, topics.HOLD, lambda m: self.tick.hold(m.data),
                                 topics.QOS_LATCHED)
        self.offer_estop()
        if self.clock_mode == 'wall':
            # In sim time the simulator owns time: a stalled plant cannot move a robot.
            period_s = max(cfg.safety.measurement_timeout_ticks * cfg.dt_s / 4.0, 0.001)
            self.create_timer(period_s, lambda: self.stops.check_watchdog(self.tick.log.last_tick),
                              clock=self.steady)
        self.get_logger().info(f'{self.mode} law, gains {cfg.run.gains}: {cfg.gain_set!r}')

    def activate(self) -> None:
        self.readiness.when_connected({topics.COMMANDS: 1}, self.needs, self._run)

    def _run(self) -> None:
        self.tick.active = True

    def deactivate(self) -> None:
        """No more commands: the driver's command watchdog stops the arm on its own
        sensors (the driver contract), as at a measurement timeout."""
        self.tick.active = False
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

    def steps(self, ready) -> None:
        """Every (stamp, tick, inputs) set that is complete now (InputSync)."""
        for stamp_ns, k, inputs in ready:
            self.tick.step(stamp_ns, k, inputs)

    # ------------------------------------------------------------ safety
    def on_second_publisher(self, topic: str, names: list[str]) -> None:
        super().on_second_publisher(topic, names)
        self.tick.hand_over_in_doubt()      # now, not at the next sample (which may not come)

    def event_time_s(self) -> float:
        return self.safety.last_t_s

    def on_estop_engaged(self) -> None:
        self.stops.zero()

    # ------------------------------------------------------------ reporting
    def diagnostic_values(self) -> dict:
        return self.tick.diagnostic_values()

    def write_results(self) -> None:
        self.write_log({}, self.tick.results())     # the per-tick log went out in chunks


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
