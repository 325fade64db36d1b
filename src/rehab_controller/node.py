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
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.closed_loop import build_controller, control, tick_time_s
from rehab_controller.reference import ReferenceSample
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_msgs_py.node_common import RehabNode, RunningStats, run_node

NODE_NAME = 'controller'
MAX_PENDING = 200   # stamps waiting for their other inputs; older ones are dropped


class ControllerNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        cfg = self.cfg
        self.mode = cfg.run.mode
        self.controller = build_controller(cfg)
        self.needs = {'reference', 'state'} | ({'wrench'} if self.mode == 'model_based' else set())
        self.pending: dict[int, dict] = {}
        self.steps = 0
        self.last_z1_norm = float('nan')
        self.latency_ms = RunningStats()   # sample stamp -> command publish (wall clock)
        self.compute_us = RunningStats()

        qos = topics.QOS_DATA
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

        n = cfg.ticks
        self.log = {
            'reference_rad': np.full((n, 2), np.nan),
            'reference_velocity_radps': np.full((n, 2), np.nan),
            'velocity_used_radps': np.full((n, 2), np.nan),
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

    # ------------------------------------------------------------------ step
    def step(self, stamp_ns: int, inputs: dict) -> None:
        start = time.perf_counter()
        dt_s = self.cfg.dt_s
        ref_msg = inputs['reference']
        k = int(round(ref_msg.t_s / dt_s))
        t_s = tick_time_s(k, dt_s)
        ref = ReferenceSample(ref_msg.position_rad, ref_msg.velocity_radps,
                              ref_msg.acceleration_radps2)
        state = inputs['state']
        force = inputs.get('wrench')
        result = control(self.controller, t_s, ref, state.position_rad, state.velocity_radps,
                         force, dt_s)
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

    # ------------------------------------------------------------ reporting
    def diagnostic_values(self) -> dict:
        values = {'steps': self.steps, 'saturated_ticks': self.controller.saturated_ticks,
                  'faulted_ticks': self.controller.faulted_ticks,
                  'z1_norm': f'{self.last_z1_norm:.3e}'}
        s = self.latency_ms.summary()
        if s['count']:
            values['latency_ms.p99'] = f"{s['p99']:.3f}"
        return values

    def on_shutdown(self) -> None:
        self.write_log(self.log, {
            'steps': self.steps, 'saturated_ticks': self.controller.saturated_ticks,
            'faulted_ticks': self.controller.faulted_ticks,
            'latency_ms': self.latency_ms.summary(), 'compute_us': self.compute_us.summary(),
        })


def main(args=None) -> int:
    return run_node(NODE_NAME, ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
