"""Controller node: the adaptive NN (or model-based) law as a ROS 2 node.

Inputs, paired by header stamp (the sample time t_k):

* /reference always;
* /observer/joint_states in output feedback, /joint_states (with velocity) otherwise;
* /interaction_wrench for the model-based law.

When every input of one stamp has arrived it runs one control step (the same
``control()`` as the offline loop) and publishes /effort_controller/commands (the
stamp rides in the layout label, see rehab_msgs_py.topics.command_msg) and
/controller/status (z1, z2, ||W_i||, ... for Figs. 7 and 12).

Run alone:  python -m rehab_controller.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.controller import build_controller, control
from rehab_controller.reference import ReferenceSample
from rehab_controller.safety import SafetyMonitor
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode, RunningStats, run_node

NODE_NAME = 'controller'
MAX_PENDING = 200   # stamps waiting for their other inputs; older ones are dropped


class ControllerNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        cfg = self.cfg
        self.mode = cfg.run.mode
        self.controller = build_controller(cfg)
        self.safety = SafetyMonitor(cfg.safety)
        self.last_measurement_ns: int | None = None
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.watchdog_commands = 0
        self.needs = {'reference', 'state'} | ({'wrench'} if self.mode == 'model_based' else set())
        self.pending: dict[int, dict] = {}
        self.latest_inputs: dict[str, tuple[int, object]] = {}
        self.steps = 0
        self.last_z1_norm = float('nan')
        self.latency_ms = RunningStats()   # sample stamp -> command publish (wall clock)
        self.compute_us = RunningStats(limit=100_000.0, resolution=1.0)   # us

        qos = topics.data_qos(self.clock_mode)
        self.pub_cmd = self.create_publisher(Float64MultiArray, topics.COMMANDS, qos)
        self.pub_status = self.create_publisher(Float64MultiArray, topics.CONTROLLER_STATUS, qos)
        self.state_topic = (topics.OBSERVER_STATES if self.mode == 'output_feedback'
                            else topics.JOINT_STATES)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self.on_reference, qos)
        self.create_subscription(JointState, self.state_topic, self.on_state, qos)
        subs = {topics.REFERENCE: 1, self.state_topic: 1}
        if self.mode == 'model_based':
            self.create_subscription(WrenchStamped, topics.WRENCH, self.on_wrench, qos)
            subs[topics.WRENCH] = 1
        self.announce_ready_when_connected({topics.COMMANDS: 1}, subs)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, topics.QOS_LATCHED)
        if self.clock_mode == 'wall':
            # In sim time the simulator owns time: a stalled plant cannot move a robot.
            period_s = max(cfg.safety.measurement_timeout_ticks * cfg.dt_s / 4.0, 0.001)
            self.create_timer(period_s, self.check_watchdog, clock=self.steady)

        n = cfg.ticks
        self.log = {
            'reference_rad': np.full((n, 2), np.nan),
            'reference_velocity_radps': np.full((n, 2), np.nan),
            'velocity_used_radps': np.full((n, 2), np.nan),
            'position_used_rad': np.full((n, 2), np.nan),
            'torque_nm': np.full((n, 2), np.nan), 'saturated': np.zeros(n, dtype=bool),
            'weight_norm': np.full((n, 2), np.nan), 'nn_torque_nm': np.full((n, 2), np.nan),
            'z2_radps': np.full((n, 2), np.nan), 'computed': np.zeros(n, dtype=bool),
        }
        self.get_logger().info(f'{self.mode} law, gains {cfg.run.gains}: '
                               f'k1 {cfg.gain_set.k1.tolist()} k2 {cfg.gain_set.k2.tolist()}')

    # ---------------------------------------------------------------- inputs
    def on_reference(self, msg: JointTrajectory) -> None:
        try:
            ref = topics.decode_reference(msg)
        except RehabError as err:
            self.reject(topics.REFERENCE, err)
            return
        self._add(ref.stamp_ns, 'reference', ref)

    def on_state(self, msg: JointState) -> None:
        try:
            sample = topics.decode_joint_state(msg, self.state_topic, need_velocity=True)
        except RehabError as err:
            self.reject(self.state_topic, err)
            return
        self._add(sample.stamp_ns, 'state', sample)

    def on_wrench(self, msg: WrenchStamped) -> None:
        try:
            stamp_ns, force = topics.decode_wrench(msg)
        except RehabError as err:
            self.reject(topics.WRENCH, err)
            return
        self._add(stamp_ns, 'wrench', force)

    def _add(self, stamp_ns: int, kind: str, value) -> None:
        if self.clock_mode == 'wall':
            self._add_realtime(stamp_ns, kind, value)
            return
        # Lockstep: wait until every input of this stamp is there (deterministic).
        entry = self.pending.setdefault(stamp_ns, {})
        entry[kind] = value
        if self.needs <= entry.keys():
            del self.pending[stamp_ns]
            # anything older can no longer be completed in order
            for old in [s for s in self.pending if s < stamp_ns]:
                del self.pending[old]
                self.count('incomplete_ticks_dropped')
            self.step(stamp_ns, entry)
        elif len(self.pending) > MAX_PENDING:
            oldest = min(self.pending)
            del self.pending[oldest]
            self.count('incomplete_ticks_dropped')

    def _add_realtime(self, stamp_ns: int, kind: str, value) -> None:
        """Wall clock: each new measurement triggers a step at once, with the newest
        reference (and wrench) not newer than it; waiting for an exact match would
        add latency, and a reference one tick old differs by ~1e-4 rad."""
        if kind != 'state':
            held = self.latest_inputs.get(kind)
            if held is None or stamp_ns >= held[0]:
                self.latest_inputs[kind] = (stamp_ns, value)
            return
        inputs = {'state': value}
        for other in self.needs - {'state'}:
            held = self.latest_inputs.get(other)
            if held is None:
                self.count('ticks_without_reference')
                return
            if held[0] != stamp_ns:
                self.count('ticks_with_older_reference')
            inputs[other] = held[1]
        self.step(stamp_ns, inputs)

    # ------------------------------------------------------------------ step
    def step(self, stamp_ns: int, inputs: dict) -> None:
        start = time.perf_counter()
        dt_s = self.cfg.dt_s
        ref_msg = inputs['reference']
        # The tick of this step: the reference's in lockstep, else the sample's.
        k = int(round(ref_msg.t_s / dt_s))
        if self.clock_mode == 'wall' and ref_msg.stamp_ns != stamp_ns:
            k += topics.tick_from_ns(stamp_ns, ref_msg.stamp_ns, self.dt_ns)
        t_s = topics.tick_time_s(k, dt_s)
        ref = ReferenceSample(ref_msg.position_rad, ref_msg.velocity_radps,
                              ref_msg.acceleration_radps2)
        state = inputs['state']
        force = inputs.get('wrench')
        self.last_measurement_ns = time.monotonic_ns()
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info('fresh measurements again; control resumes')
        result = control(self.controller, self.safety, t_s, ref, state.position_rad,
                         state.velocity_radps, force, dt_s)
        if result.fault is not None and result.law is None and self.safety.active_stop:
            self.get_logger().error(f'safe stop, commanding 0 N m: {result.fault}',
                                    throttle_duration_sec=1.0)
        self.pub_cmd.publish(topics.command_msg(result.torque_nm, stamp_ns))
        if self.clock_mode == 'wall':
            self.latency_ms.add((time.time_ns() - stamp_ns) * 1e-6)
        law = result.law
        nan2 = (np.nan, np.nan)
        z1 = law.errors.z1 if law else nan2
        z2 = law.errors.z2 if law else nan2
        wn = law.weight_norm if law else nan2
        nn = law.nn_torque_nm if law else nan2
        raw = law.torque_nm if law else nan2
        self.pub_status.publish(topics.status_msg({
            't_s': t_s, 'z1_1': z1[0], 'z1_2': z1[1], 'z2_1': z2[0], 'z2_2': z2[1],
            'weight_norm_1': wn[0], 'weight_norm_2': wn[1], 'nn_torque_1': nn[0],
            'nn_torque_2': nn[1], 'torque_raw_1': raw[0], 'torque_raw_2': raw[1],
            'saturated': float(result.saturated), 'faulted': float(result.fault is not None),
            'velocity_used_1': state.velocity_radps[0],
            'velocity_used_2': state.velocity_radps[1]}))
        if 0 <= k < len(self.log['computed']):
            log = self.log
            log['reference_rad'][k] = ref.position_rad
            log['reference_velocity_radps'][k] = ref.velocity_radps
            log['velocity_used_radps'][k] = state.velocity_radps
            log['position_used_rad'][k] = state.position_rad
            log['torque_nm'][k] = result.torque_nm
            log['saturated'][k] = result.saturated
            log['weight_norm'][k] = wn
            log['nn_torque_nm'][k] = nn
            log['z2_radps'][k] = z2
            log['computed'][k] = True
        if law is not None:
            self.last_z1_norm = float(np.hypot(*law.errors.z1))
        self.steps += 1
        self.compute_us.add((time.perf_counter() - start) * 1e6)

    # ------------------------------------------------------------ safety
    def on_estop(self, msg: Bool) -> None:
        if msg.data:
            if self.safety.engage_estop():
                self.get_logger().error('EMERGENCY STOP engaged: commanding 0 N m until reset')
            self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))
        elif self.safety.reset_estop():
            self.get_logger().warning('emergency stop reset: control resumes')

    def check_watchdog(self) -> None:
        """No fresh measurement for measurement_timeout_ticks: command zero torque."""
        if self.last_measurement_ns is None:
            return          # not armed before the first measurement
        age_ticks = (time.monotonic_ns() - self.last_measurement_ns) // self.dt_ns
        if not self.safety.measurement_stale(age_ticks):
            return
        if not self.watchdog_tripped:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            self.get_logger().error(f'no fresh measurement for {age_ticks} ticks: '
                                    f'commanding 0 N m')
        self.watchdog_commands += 1
        self.pub_cmd.publish(topics.command_msg((0.0, 0.0)))

    # ------------------------------------------------------------ reporting
    def diagnostic_values(self) -> dict:
        values = {'steps': self.steps, 'saturated_ticks': self.controller.saturated_ticks,
                  'faulted_ticks': self.controller.faulted_ticks,
                  'z1_norm': f'{self.last_z1_norm:.3e}',
                  'watchdog_trips': self.watchdog_trips, 'estop': self.safety.estop,
                  'safe_stop': self.safety.safe_stop_reason or ''}
        s = self.latency_ms.summary()
        if s['count']:
            values['latency_ms.p99'] = f"{s['p99']:.3f}"
        return values

    def on_shutdown(self) -> None:
        self.write_log(self.log, {
            'steps': self.steps, 'saturated_ticks': self.controller.saturated_ticks,
            'faulted_ticks': self.controller.faulted_ticks,
            'latency_ms': self.latency_ms.summary(), 'compute_us': self.compute_us.summary(),
            'watchdog_trips': self.watchdog_trips, 'watchdog_commands': self.watchdog_commands,
            'estop_count': self.safety.estop_count, 'stopped_ticks': self.safety.stopped_ticks,
            'safe_stop': self.safety.safe_stop_reason,
        })


def main(args=None) -> int:
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
