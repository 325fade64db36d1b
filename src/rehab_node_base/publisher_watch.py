"""The single-publisher watch: a topic that must have exactly one publisher is
checked in the graph every 50 ms, and a second one is reported once, by node name
(or by its writer's GID while DDS has not named its node yet)."""
from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ['PublisherWatch', 'publisher_name']

UNNAMED = '<unnamed writer'   # a publisher whose node DDS has not named yet


def publisher_name(info) -> str:
    """'/namespace/node' of a TopicEndpointInfo, or '<unnamed writer GID>' while its
    node is ``_NODE_NAME_UNKNOWN_`` to the graph (not discovered yet, or no ROS node)."""
    if info.node_name == '_NODE_NAME_UNKNOWN_':
        gid = ''.join(f'{b:02x}' for b in info.endpoint_gid)
        return f'{UNNAMED} {gid[:24]}>'
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


class PublisherWatch:
    """``on_second(topic, names)`` is called once per topic.  Every 50 ms: the
    controller must stop commanding within 0.25 s of a second publisher's
    appearance, and discovery itself takes part of that."""

    def __init__(self, node, on_second: Callable[[str, list[str]], None], clock,
                 period_s: float = 0.05):
        self.node, self.on_second = node, on_second
        self.clock, self.period_s = clock, period_s
        self.topics: list[str] = []
        self.second_publishers: dict[str, list[str]] = {}   # topic -> publisher nodes
        self._renamed_s: dict[str, float] = {}
        self._timer = None

    def watch(self, topic: str) -> None:
        if topic in self.topics:
            return
        self.topics.append(topic)
        if self._timer is None:
            self._timer = self.node.create_timer(self.period_s, self.check, clock=self.clock)

    def check(self) -> None:
        node = self.node
        for topic in self.topics:
            known = self.second_publishers.get(topic)
            if known is not None:
                self._rename(topic, known)
                continue
            # the count is cheap; the endpoint infos (names, QoS objects) are not
            if node.count_publishers(topic) <= 1:
                continue
            infos = node.get_publishers_info_by_topic(topic)
            if len(infos) > 1:
                names = sorted(publisher_name(i) for i in infos)
                self.second_publishers[topic] = names
                node.get_logger().error(f'{len(names)} publishers on {topic} (exactly one '
                                        f'expected): {names}')
                self.on_second(topic, names)

    def _rename(self, topic: str, known: list[str]) -> None:
        """A writer first shown by its GID (its participant's node list arrives after
        its endpoints): look again once a second, so the report ends with its name."""
        now = time.monotonic()
        if not any(n.startswith(UNNAMED) for n in known) or \
                now - self._renamed_s.get(topic, 0.0) < 1.0:
            return
        self._renamed_s[topic] = now
        names = sorted(publisher_name(i) for i in self.node.get_publishers_info_by_topic(topic))
        if len(names) > 1 and names != known:
            self.second_publishers[topic] = names
            self.node.get_logger().error(f'publishers on {topic} now: {names}')

    def destroy(self) -> None:
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
