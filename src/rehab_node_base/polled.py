"""A subscription that the node's own loop takes from, not the executor.

Why: the wall-clock plant applies the newest command at each tick boundary, so a
command only has to be in the reader's queue by then.  Taken by the executor, every
message first wakes the executor thread and waits for it and for the GIL; under a
2 kHz flood of bad commands that wait, not the rejection's CPU, delayed the good
commands by milliseconds (bench/flood_benchmark.py measures it).  Taken here,
in the plant's loop thread, a flood costs one take and one cheap refusal per message
and wakes no other thread.

The rcl subscription is created on the node (the graph shows it as the node's, with
its QoS), exactly as ``Node.create_subscription`` does, but it is not registered with
the node, so no executor sees it: only the thread that calls :meth:`take` ever takes
from it (rcl subscriptions are not meant to be taken from by two threads at once).
"""
from __future__ import annotations

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.type_support import check_is_valid_msg_type

from rehab_node_base.wall_clock import wall_ns

__all__ = ['PolledSubscription']


class PolledSubscription:
    """Raw (serialized CDR) messages of ``topic``, taken on demand.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose reader it is (its name in the graph).
    msg_type : type
        The ROS message class (the topic's type; messages stay serialized).
    topic : str
    qos : QoSProfile
        Its depth is how many messages may wait between two takes before the oldest
        are replaced (KEEP_LAST); size it for the worst burst.
    """

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile):
        self.msg_type = msg_type
        self.topic = topic
        self.qos = qos
        self._empty_ns: int | None = None        # wall_ns when a take last found none
        check_is_valid_msg_type(msg_type)        # also loads its type support
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                               qos.get_c_qos_profile())

    def take(self) -> tuple[bytes, int] | None:
        """The oldest waiting message as ``(cdr bytes, received_ns)``, or None.

        ``received_ns``: when the middleware received it, on the wall clock that does
        not step (rehab_node_base.wall_clock, the clock of our stamps), so a message's
        latency does not include how long it waited here for the loop; now where rmw
        gives no receive time.  rmw stamps the receipt on the system clock, so the
        wait is measured there, and bounded by the time since the reader was last found
        empty (the message was not there yet): a step of the system clock cannot bend it."""
        taken = self._handle.take_message(self.msg_type, True)
        if taken is None:
            self._empty_ns = wall_ns()
            return None
        buf, info = taken
        received = info.get('received_timestamp') if isinstance(info, dict) else None
        now = wall_ns()
        wait = max(0, time.time_ns() - int(received)) if received else 0
        if self._empty_ns is not None:
            wait = min(wait, max(0, now - self._empty_ns))
        return buf, now - wait

    def destroy(self) -> None:
        self._handle.destroy_when_not_in_use()
