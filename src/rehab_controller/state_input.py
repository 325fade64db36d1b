"""The controller's state samples: decoded, within reach of the last accepted one
(the sensor's own topic; the observer's output is gated at its input), newer than
the last (stamp gate), and withheld while their stream is in doubt."""
from __future__ import annotations

import time

from rehab_msgs_py.errors import ImplausibleSampleError, RehabError

__all__ = ['StateInput']


class StateInput:
    """``node``: a rehab_node_base.node.RehabNode (wire, checks, counters, clock)."""

    def __init__(self, node, topic: str, sensor_topic: str):
        self.node, self.topic = node, topic
        self.gate = node.checks.stamp_gate(topic)
        self.plausible = (node.checks.plausibility_gate(topic) if topic == sensor_topic
                          else None)

    def take(self, msg):
        """The accepted sample (rehab_msgs_py.topics.JointSample), or None."""
        node, topic, plausible = self.node, self.topic, self.plausible
        received_ns = time.monotonic_ns()
        try:
            sample = node.wire.decode_state(msg, topic, need_velocity=True)
            if plausible is not None:     # the sensor's own positions and velocity
                plausible.check(sample.position_rad, sample.stamp_ns, received_ns)
                plausible.check_velocity(sample.velocity_radps, sample.stamp_ns, received_ns)
            self.gate.check(sample.stamp_ns, node.gate_now_ns(self.gate))
        except ImplausibleSampleError as err:
            node.checks.reject_implausible(topic, err)
            return None
        except RehabError as err:
            node.counts.reject(topic, err)
            return None
        if plausible is not None:
            plausible.accept(sample.position_rad, sample.stamp_ns, received_ns)
            if node.checks.withhold_in_doubt(plausible, received_ns):
                return None
        return sample
