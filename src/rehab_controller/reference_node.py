"""Reference node: streams q_d, q_d', q_d'' ahead of time on /reference.

Like a trajectory streamer, it sends a JointTrajectory horizon: the points of the
next HORIZON_TICKS ticks (100 ms), re-sent every RESEND_TICKS (50 ms), so the
reference is off the per-tick path.  ``header.stamp`` is the stamp of tick 0 and
point j has ``time_from_start`` = k_j dt; the controller looks up the point of the
tick of each sample.

* Sim clock: it follows /clock (the plant owns time) and sends the next horizon
  when the newest one reaches less than RESEND_TICKS ahead.  The controller waits
  until it holds the point of t_k, so the lockstep stays deterministic.
* Wall clock: the first /joint_states sample fixes tick 0 (then it unsubscribes);
  a steady timer sends the horizon from the current tick every RESEND_TICKS.

Run alone:  python -m rehab_controller.reference_node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

import time
from typing import NoReturn

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.reference import Reference
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node

NODE_NAME = 'reference'
HORIZON_TICKS = topics.REFERENCE_HORIZON_TICKS   # 100 ms ahead
RESEND_TICKS = topics.REFERENCE_RESEND_TICKS     # re-sent every 50 ms


class ReferenceNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.active = False

    def configure(self) -> None:
        super().configure()
        self.reference = Reference(self.cfg.scenario)
        self.origin_ns: int | None = 0 if self.clock_mode == 'sim' else None
        self.origin_monotonic_ns = 0
        self.sent_until = 0          # first tick not yet sent
        self.published = 0
        self.gate = self.checks.stamp_gate(topics.JOINT_STATES)
        qos = topics.data_qos(self.clock_mode)
        self.pub = self.create_publisher(JointTrajectory, topics.REFERENCE, qos)
        if self.clock_mode == 'sim':
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, topics.QOS_CLOCK)
            needs = {topics.CLOCK: 1}
        else:
            self._first_sample = self.create_subscription(
                JointState, topics.JOINT_STATES, self.on_first_sample, qos)
            self.create_timer(RESEND_TICKS * self.cfg.dt_s, self.on_timer, clock=self.steady)
            needs = {topics.JOINT_STATES: 1}
        self.needs = needs

    def activate(self) -> None:
        self.readiness.when_connected({topics.REFERENCE: 1}, self.needs, self._run)

    def _run(self) -> None:
        self.active = True

    def deactivate(self) -> None:
        self.active = False

    def on_clock(self, msg: Clock) -> None:
        try:
            k = topics.tick_from_ns(topics.stamp_to_ns(msg.clock), 0, self.dt_ns)
        except (AttributeError, ValueError) as err:
            self.counts.reject(topics.CLOCK, err)
            return
        if k + RESEND_TICKS >= self.sent_until:
            self.send_from(k)

    def on_first_sample(self, msg: JointState) -> None:
        if self.origin_ns is not None:
            return
        try:
            topics.check_joint_names(list(msg.name), topics.JOINT_STATES,
                                     self.cfg.robot.joint_names)
            stamp_ns = topics.stamp_to_ns(msg.header.stamp)
            self.gate.check(stamp_ns, self.now_ns())     # a bogus first stamp must not fix tick 0
            self.origin_ns = stamp_ns
        except (RehabError, AttributeError, ValueError) as err:
            self.counts.reject(topics.JOINT_STATES, err)
            return
        self.origin_monotonic_ns = time.monotonic_ns()
        self.destroy_subscription(self._first_sample)   # one sample is all it needs
        self.send_from(0)

    def on_timer(self) -> None:
        if self.origin_ns is not None:
            self.send_from((time.monotonic_ns() - self.origin_monotonic_ns) // self.dt_ns)

    def send_from(self, first_tick: int) -> None:
        if not self.active:
            return
        dt_s = self.cfg.dt_s
        ticks = range(first_tick, first_tick + HORIZON_TICKS)
        values = [self.reference.sample_values(topics.tick_time_s(k, dt_s)) for k in ticks]
        position, velocity, acceleration = zip(*values, strict=True)
        # the JointTrajectory as raw CDR (rehab_msgs_py.fastpath)
        self.pub.publish(topics.reference_horizon_cdr(
            self.origin_ns, first_tick, self.dt_ns, position, velocity, acceleration,
            names=self.cfg.robot.joint_names))
        self.sent_until = first_tick + HORIZON_TICKS
        self.published += 1

    def diagnostic_values(self) -> dict:
        return {'published': self.published}

    def write_results(self) -> None:
        self.write_log({}, {'published': self.published})


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
