"""/rehab/estop and ``~/reset_estop`` for a node with a safety side (plant,
controller, driver), behind the latch of rehab_safety.estop: only ``true`` engages,
nothing on the topic releases, and only the service, at rest, resets."""
from __future__ import annotations

from collections.abc import Callable

from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rehab_msgs_py import topics
from rehab_msgs_py.errors import MalformedMessageError
from rehab_node_base.counters import Counters
from rehab_node_base.polled import PolledSubscription
from rehab_safety.estop import EstopLatch

__all__ = ['EstopInput']


class EstopInput:
    """``on_engaged``: the node's immediate reaction (the controller's 0 N m);
    ``changed``: publish the safety state now (diagnostics' force_update)."""

    def __init__(self, node, side, counters: Counters, rest_velocity_radps: float,
                 on_engaged: Callable[[], None], changed: Callable[[], None],
                 polled: bool = False):
        """``polled``: the robot side's wall loop takes the e-stop itself at every tick
        (:meth:`poll`), as a drive reads its e-stop input each cycle: an executor busy
        with other work (a composed process under load) would deliver it late."""
        self.node, self.side, self.counters = node, side, counters
        self.on_engaged, self.changed = on_engaged, changed
        self.latch = EstopLatch(rest_velocity_radps)
        self.service = node.create_service(Trigger, '~/reset_estop', self._on_reset)
        self.polled = PolledSubscription(node, Bool, topics.ESTOP, topics.QOS_LATCHED) \
            if polled else None
        if polled:
            counters.received.setdefault(topics.ESTOP, 0)
        else:
            self.subscription = node.create_subscription(Bool, topics.ESTOP, self.on_bytes,
                                                         topics.QOS_LATCHED, raw=True)

    def poll(self) -> None:
        """Every e-stop message waiting (polled mode), oldest first."""
        while (taken := self.polled.take()) is not None:
            self.counters.received[topics.ESTOP] += 1
            self.on_bytes(taken[0])

    def on_bytes(self, buf: bytes) -> None:
        """Raw: a message that is no valid Bool (garbage, or a bool byte other than 0
        or 1, which rclpy would read as true) is counted as malformed
        (``rejected/rehab/estop`` and ``estop_malformed``) AND engages the e-stop.
        Only ``true`` engages and nothing on the topic releases, so an unreadable
        message can only have meant "stop", the side a fault must fail to."""
        try:
            value = topics.decode_bool(buf, topics.ESTOP)
        except MalformedMessageError as err:
            self.counters.reject(topics.ESTOP, err)
            self.counters.count('estop_malformed')
            value = True
        self.on_value(value)

    def on_value(self, value: bool) -> None:
        if not value:
            self.refuse_topic_reset()
            return
        self.latch.engage()
        newly = self.side.engage_estop()
        if newly:
            self.node.get_logger().error('EMERGENCY STOP engaged: stopping the arm until reset')
        self.on_engaged()
        if newly:   # at once, as diagnostic_updater's force_update, not at the 1 Hz beat
            self.changed()

    def refuse_topic_reset(self) -> None:
        """``false`` while latched: refused, counted (``estop_topic_resets_refused``)
        and logged; otherwise there is nothing to do."""
        if not self.latch.engaged:
            return
        reason = self.latch.topic_false()
        self.counters.count('estop_topic_resets_refused')
        if self.counters.log is not None:
            self.counters.log('estop false', lambda: f'{reason} '
                              f'({self.counters.get("estop_topic_resets_refused")} so far)')

    def refused_note(self) -> str:
        """'; N false on /rehab/estop refused' for a status message, or ''."""
        n = self.counters.get('estop_topic_resets_refused')
        return f'; {n} false on {topics.ESTOP} refused (reset: ~/reset_estop at rest)' \
            if n else ''

    def _on_reset(self, request, response):
        response.success, response.message = self.latch.request_reset(self.side.speed_radps)
        if response.success and self.side.reset_estop():
            self.node.get_logger().warning('emergency stop reset through the service')
        self.node.get_logger().info(f'reset_estop: {response.message}')
        return response
