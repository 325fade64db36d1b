"""The recorder's clock in sim time, following the /clock messages it records.

Its diagnostics carry sim time without a 1 kHz /clock subscription in Python: the
node's clock is set from the newest recorded /clock stamp, by an executor timer only
(never from the taker thread, which owns the subscriptions).
"""
from __future__ import annotations

from rclpy.time import Time

__all__ = ['SimClockFollower']


class SimClockFollower:
    def __init__(self, node, sink, period_s: float = 0.1):
        self.node, self.sink = node, sink
        node.get_clock()._set_ros_time_is_active(True)
        node.get_clock().set_ros_time_override(Time(nanoseconds=0))
        self._set_ns = 0
        node.create_timer(period_s, self.follow, clock=node.steady)

    def follow(self) -> None:
        now = self.sink.sim_now_ns
        if now != self._set_ns:
            self._set_ns = now
            self.node.get_clock().set_ros_time_override(Time(nanoseconds=now))
