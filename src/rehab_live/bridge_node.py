"""The live view: the contract's topics on a Foxglove WebSocket server (foxglove-sdk).

    python -m rehab_live.bridge_node --ros-args -p runtime.port:=8765

Started by ``bringup.py --live [PORT]``.  Foxglove (app or web) opens
``ws://127.0.0.1:8765`` and sees every contract topic with its ROS 2 schema
(``ros2msg``), messages as the CDR bytes DDS delivered (``cdr``), nothing re-encoded.

Never on the control path:
* its own process, started after the graph; no node waits for it;
* BEST_EFFORT, KEEP_LAST 1 subscriptions on the per-tick topics (a reliable writer
  never waits for a best-effort reader), on a helper node the executor never spins:
  a timer at ``runtime.rate_hz`` (default 50 Hz) takes the newest message of each,
  so Python runs 50 times a second, not 1000 times per topic;
* nothing is taken while no viewer is subscribed to a channel;
* the latched topics (/rehab/estop, /rehab/run_info) and /diagnostics
  are forwarded whole (they are slow).
* It binds 127.0.0.1 unless ``runtime.host`` says otherwise.
* The arm in 3D (rehab_live.arm_view): the URDF on /robot_description, and for every
  /joint_states it forwards the link transforms at the same stamp on /tf.  Foxglove's
  3D panel shows the URDF moving with the arm.
Message times are the messages' own stamps (sim time in lockstep), else the newest
stamp seen, so Foxglove's timeline follows the robot's time.
"""
from __future__ import annotations

import time
from typing import NoReturn

import foxglove
import rclpy

from rehab_config.errors import ConfigError
from rehab_live.arm_view import ArmView
from rehab_live.foxglove_io import (
    FAST_QOS,
    LATCHED_QOS,
    SLOW_QOS,
    DescriptionRequests,
    cdr_channel,
    message_class,
    noop,
)
from rehab_live.schemas import LIVE_TOPICS, cdr_stamp_ns
from rehab_msgs_py import contract
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node

__all__ = ['NODE_NAME', 'LiveBridgeNode', 'main']

NODE_NAME = 'live'

class LiveBridgeNode(RehabNode):
    """Forwards while active; cleanup stops the server."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.active = False

    def configure(self) -> None:
        super().configure()
        self.host, self.port, rate_hz = self.rt.host, self.rt.port, self.rt.rate_hz
        self.requests = DescriptionRequests()
        try:
            self.server = foxglove.start_server(name='rehab live view', host=self.host,
                                                port=self.port,
                                                server_listener=self.requests)
        except RuntimeError as err:   # e.g. the port is taken
            raise ConfigError(f'runtime.port: cannot serve on {self.host}:{self.port}: '
                              f'{err}') from None
        self.port = self.server.port   # port 0 picks a free one
        self.sub_node = rclpy.create_node(f'{NODE_NAME}_subscriptions', context=self.context,
                                          start_parameter_services=False)
        self.entries = []
        for topic in LIVE_TOPICS:
            cls = message_class(topic.msgtype)
            qos = LATCHED_QOS if topic.latched else FAST_QOS if topic.decimate else SLOW_QOS
            sub = self.sub_node.create_subscription(cls, topic.name, noop, qos, raw=True)
            self.entries.append((topic, cls, sub, cdr_channel(topic.name, topic.msgtype)))
        self.arm = ArmView(self, self.cfg, self.requests)   # the arm in 3D
        self.sent = 0
        self.taken = 0
        self.last_stamp_ns = 0
        self.forward_cpu_s = 0.0
        self.create_timer(1.0 / rate_hz, self.forward, clock=self.steady)
        print(f'live view: Foxglove WebSocket on ws://{self.host}:{self.port} '
              f'({len(self.entries)} topics, {rate_hz:g} Hz)', flush=True)

    def activate(self) -> None:
        self.active = True

    def deactivate(self) -> None:
        self.active = False

    def cleanup(self) -> None:
        self.end_run()
        super().cleanup()

    def forward(self) -> None:
        """Take what waits (the newest, for the per-tick topics) and send it to viewers."""
        if not self.active:
            return
        cpu0 = time.process_time()
        self.arm.send_description_if_asked(self.last_stamp_ns)
        frames = self.arm.wants_frames()
        for topic, cls, sub, channel in self.entries:
            tf_source = frames and topic.name == contract.JOINT_STATES
            if not (channel.has_sinks() or tf_source):
                continue
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(cls, True)
                    if taken is None:
                        break
                    self.taken += 1
                    data = taken[0]
                    stamp = cdr_stamp_ns(topic.msgtype, data)
                    if stamp is not None:
                        self.last_stamp_ns = max(self.last_stamp_ns, stamp)
                    channel.log(data, log_time=stamp if stamp is not None
                                else self.last_stamp_ns)
                    self.sent += 1
                    if tf_source:
                        self.arm.send_frames(data, stamp)
        self.forward_cpu_s += time.process_time() - cpu0

    @property
    def messages_sent(self) -> int:
        return self.sent + self.arm.sent

    def diagnostic_values(self) -> dict:
        return {'url': f'ws://{self.host}:{self.port}', 'messages_sent': self.messages_sent,
                'messages_taken': self.taken, 'forward_cpu_s': round(self.forward_cpu_s, 3)}

    def write_results(self) -> None:
        print(f'live view: sent {self.messages_sent} messages, forwarding took '
              f'{self.forward_cpu_s:.3f} s CPU, the process {time.process_time():.2f} s',
              flush=True)
        self.server.stop()
        self.sub_node.destroy_node()


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, LiveBridgeNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
