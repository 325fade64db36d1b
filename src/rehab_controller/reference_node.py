"""Reference node: publishes q_d, q_d', q_d'' for every sample on /reference.

It is driven by /joint_states: for the sample stamped t_k it publishes the
reference at trajectory time t = k dt, stamped t_k, so the controller pairs the two
by stamp.  Trajectory time starts at the first sample it sees (t = 0 in sim time).

Run alone:  python -m rehab_controller.reference_node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from rehab_controller.reference import Reference
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_node_base.node import RehabNode, run_node

NODE_NAME = 'reference'


class ReferenceNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.reference = Reference(self.cfg.scenario)
        self.origin_ns: int | None = 0 if self.clock_mode == 'sim' else None
        self.published = 0
        qos = topics.data_qos(self.clock_mode)
        self.pub = self.create_publisher(JointTrajectory, topics.REFERENCE, qos)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_joint_state, qos)
        self.announce_ready_when_connected({topics.REFERENCE: 1}, {topics.JOINT_STATES: 1})

    def on_joint_state(self, msg: JointState) -> None:
        try:
            stamp_ns = topics.stamp_to_ns(msg.header.stamp)
        except (RehabError, AttributeError, ValueError) as err:
            self.reject(topics.JOINT_STATES, err)
            return
        if self.origin_ns is None:
            self.origin_ns = stamp_ns
        k = topics.tick_from_ns(stamp_ns, self.origin_ns, self.dt_ns)
        t_s = topics.tick_time_s(k, self.cfg.dt_s)
        ref = self.reference.sample(t_s)
        self.pub.publish(topics.reference_msg(stamp_ns, t_s, ref.position_rad,
                                              ref.velocity_radps, ref.acceleration_radps2))
        self.published += 1

    def diagnostic_values(self) -> dict:
        return {'published': self.published}

    def on_shutdown(self) -> None:
        self.write_log({}, {'published': self.published})


def main(args=None) -> int:
    return run_node(NODE_NAME, ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
