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
* the latched topics (/rehab/ready, /rehab/estop, /rehab/run_info) and /diagnostics
  are forwarded whole (they are slow).
* It binds 127.0.0.1 unless ``runtime.host`` says otherwise.
Message times are the messages' own stamps (sim time in lockstep), else the newest
stamp seen, so Foxglove's timeline follows the robot's time.
"""
from __future__ import annotations

import importlib
import time
from typing import NoReturn

import foxglove
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rehab_config.errors import ConfigError
from rehab_live.schemas import LIVE_TOPICS, cdr_stamp_ns, ros2msg_schema
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node

__all__ = ['NODE_NAME', 'LiveBridgeNode', 'main']

NODE_NAME = 'live'

_FAST = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
_LATCHED = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
_SLOW = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)


def message_class(msgtype: str) -> type:
    """'sensor_msgs/msg/JointState' -> sensor_msgs.msg.JointState."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _noop(_msg) -> None:
    pass


class LiveBridgeNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.host, self.port, rate_hz = self.rt.host, self.rt.port, self.rt.rate_hz
        try:
            self.server = foxglove.start_server(name='rehab live view', host=self.host,
                                                port=self.port)
        except RuntimeError as err:   # e.g. the port is taken
            raise ConfigError(f'runtime.port: cannot serve on {self.host}:{self.port}: '
                              f'{err}') from None
        self.port = self.server.port   # port 0 picks a free one
        self.sub_node = rclpy.create_node(f'{NODE_NAME}_subscriptions', context=self.context,
                                          start_parameter_services=False)
        self.entries = []
        for topic in LIVE_TOPICS:
            cls = message_class(topic.msgtype)
            qos = _LATCHED if topic.latched else _FAST if topic.decimate else _SLOW
            sub = self.sub_node.create_subscription(cls, topic.name, _noop, qos, raw=True)
            channel = foxglove.Channel(
                topic.name, message_encoding='cdr',
                schema=foxglove.Schema(name=topic.msgtype, encoding='ros2msg',
                                       data=ros2msg_schema(topic.msgtype)))
            self.entries.append((topic, cls, sub, channel))
        self.sent = 0
        self.taken = 0
        self.last_stamp_ns = 0
        self.forward_cpu_s = 0.0
        self.create_timer(1.0 / rate_hz, self.forward, clock=self.steady)
        print(f'live view: Foxglove WebSocket on ws://{self.host}:{self.port} '
              f'({len(self.entries)} topics, {rate_hz:g} Hz)', flush=True)

    def forward(self) -> None:
        """Take what waits (the newest, for the per-tick topics) and send it to viewers."""
        cpu0 = time.process_time()
        for topic, cls, sub, channel in self.entries:
            if not channel.has_sinks():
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
        self.forward_cpu_s += time.process_time() - cpu0

    def diagnostic_values(self) -> dict:
        return {'url': f'ws://{self.host}:{self.port}', 'messages_sent': self.sent,
                'messages_taken': self.taken, 'forward_cpu_s': round(self.forward_cpu_s, 3)}

    def on_shutdown(self) -> None:
        print(f'live view: sent {self.sent} messages, forwarding took '
              f'{self.forward_cpu_s:.3f} s CPU, the process {time.process_time():.2f} s',
              flush=True)
        self.server.stop()
        self.sub_node.destroy_node()


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, LiveBridgeNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
