"""Observer node: /joint_states (positions) -> /observer/joint_states (+ velocity estimate).

The output keeps the stamp of the measurement it came from, its position is that
measurement, and its velocity is x2_hat = pi_2 / eps of the high-gain observer.  A
missing sample (a gap of n > 1 ticks in the stamps) advances the observer n times
with the newest position held, so its discretization stays exact.

Run alone:  python -m rehab_observer.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import time
from typing import NoReturn

from sensor_msgs.msg import JointState

from rehab_msgs_py import topics
from rehab_msgs_py.errors import ImplausibleSampleError, RehabError
from rehab_node_base.node import RehabNode, RunningStats
from rehab_node_base.process import run_node
from rehab_observer.high_gain import HighGainObserver

NODE_NAME = 'observer'
MAX_GAP_TICKS = 100   # a longer silence restarts the observer instead of extrapolating


class ObserverNode(RehabNode):

    def __init__(self):
        super().__init__(NODE_NAME)
        self.active = False

    def configure(self) -> None:
        super().configure()
        self.observer = HighGainObserver.from_config(self.cfg)
        self.last_stamp_ns: int | None = None
        self.gate = self.checks.stamp_gate(topics.JOINT_STATES)
        self.plausible = self.checks.plausibility_gate(topics.JOINT_STATES)
        self.first_stamp_ns: int | None = None      # the run time of our events counts from it
        self.watch.watch(topics.JOINT_STATES)    # reported; the controller stops
        self.updates = 0
        self.processing_us = RunningStats(limit=100_000.0, resolution=1.0)   # us
        qos = topics.data_qos(self.clock_mode)
        self.pub = self.create_recorded_publisher(JointState, topics.OBSERVER_STATES, qos)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_joint_state,
                                 topics.state_reader_qos(self.clock_mode),
                                 raw=True, counted_by_callback=True)

    def activate(self) -> None:
        self.readiness.when_connected({topics.OBSERVER_STATES: 1}, {topics.JOINT_STATES: 1},
                                      self._run)

    def _run(self) -> None:
        self.active = True

    def deactivate(self) -> None:
        self.active = False       # samples still update the estimate; nothing is sent

    def on_joint_state(self, msg: bytes) -> None:
        start = time.perf_counter()
        self.counts.received[topics.JOINT_STATES] += 1
        received_ns = time.monotonic_ns()
        try:
            sample = self.wire.decode_state(msg, topics.JOINT_STATES)
            # within reach of the last accepted sample (checked first: a rejected sample
            # must not become the stamp gate's "last" either), then newer, near our clock
            self.plausible.check(sample.position_rad, sample.stamp_ns, received_ns)
            self.gate.check(sample.stamp_ns, self.gate_now_ns(self.gate))
        except ImplausibleSampleError as err:
            self.checks.reject_implausible(topics.JOINT_STATES, err)
            return
        except RehabError as err:
            self.counts.reject(topics.JOINT_STATES, err)
            return
        self.plausible.accept(sample.position_rad, sample.stamp_ns, received_ns)
        if self.first_stamp_ns is None:
            self.first_stamp_ns = sample.stamp_ns
        steps = 1
        if self.last_stamp_ns is not None and sample.stamp_ns > self.last_stamp_ns:
            # A driver stamping with its actual (jittery) sampling time: at least one
            # step per new sample, more when samples were missed.
            steps = max(1, topics.tick_from_ns(sample.stamp_ns, self.last_stamp_ns, self.dt_ns))
            if steps > MAX_GAP_TICKS:
                self.get_logger().warning(f'{steps} ticks without a sample; observer restarted')
                self.counts.count('observer_restarts')
                self.observer.reset(sample.position_rad)   # at rest there: no peaking
                steps = 1
            elif steps > 1:
                self.counts.count('missed_samples', steps - 1)
        self.last_stamp_ns = sample.stamp_ns
        velocity = self.observer.update_over_gap(sample.position_rad, steps)
        self.updates += 1
        if not self.active or self.checks.withhold_in_doubt(self.plausible, received_ns):
            return
        self.pub.publish(self.wire.state_out(sample.stamp_ns, sample.position_rad, velocity))
        self.processing_us.add((time.perf_counter() - start) * 1e6)

    def event_time_s(self) -> float:
        """Run time of our newest accepted sample [s], counted from our first one."""
        if self.first_stamp_ns is None:
            return 0.0
        return (self.gate.last_ns - self.first_stamp_ns) * 1e-9

    def diagnostic_values(self) -> dict:
        s = self.processing_us.summary()
        return {'updates': self.updates,
                'processing_us.p99': None if s['p99'] is None else f"{s['p99']:.1f}"}

    def write_results(self) -> None:
        self.write_log({}, {'updates': self.updates,
                            'processing_us': self.processing_us.summary()})


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, ObserverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
