"""When time may start: every node of ``runtime.expect_ready`` said it is ready on
the latched /rehab/ready, and our writers matched their readers.  Discovery is
asymmetric: a node may say it is ready before our writer has matched its reader,
and a volatile sample sent then would be lost."""
from __future__ import annotations

from collections.abc import Callable

from std_msgs.msg import String

from rehab_config.errors import ConfigError
from rehab_msgs_py import topics

__all__ = ['Readiness', 'parse_readers']


def parse_readers(text: str) -> dict[str, int]:
    """``runtime.expect_readers``: ``'/joint_states=2,/clock=1'`` -> {topic: readers}."""
    out = {}
    for item in filter(None, text.split(',')):
        topic, _, count = item.partition('=')
        if not topic.startswith('/') or not count.isdigit():
            raise ConfigError(f'runtime.expect_readers: expected topic=count,..., got {item!r}')
        out[topic] = int(count)
    return out


def matched_readers(node, topic: str) -> int:
    """Readers our own writer of ``topic`` has matched: what delivery needs.  The
    graph's count (count_subscribers) may already see a reader our writer has not
    matched yet."""
    pub = next((p for p in node.publishers if p.topic_name == topic), None)
    return node.count_subscribers(topic) if pub is None else pub.get_subscription_count()


def writers_matched(node, readers: dict[str, int]) -> bool:
    return all(matched_readers(node, t) >= n for t, n in readers.items())


class Readiness:
    def __init__(self, node, rt, clock):
        self.node, self.clock = node, clock
        self.expected_ready = set(rt.expect_ready.split(',')) - {''}
        # topic -> readers our writer of it must match before we say ready (bringup)
        self.expected_readers = parse_readers(rt.expect_readers)
        self._pub = node.create_publisher(String, topics.READY, topics.QOS_LATCHED)
        self._sent = False
        self._timer = None

    def announce_when_connected(self, publishers: dict[str, int],
                                subscriptions: dict[str, int]) -> None:
        """Publish our name on /rehab/ready once these topics have enough peers.
        ``publishers``: topic of one of ours -> readers it needs at least (more if
        ``runtime.expect_readers`` names more); ``subscriptions``: topic -> publishers."""
        pubs = {t: max(n, self.expected_readers.get(t, 0)) for t, n in publishers.items()}
        node = self.node

        def check() -> None:
            if self._sent or not writers_matched(node, pubs) or \
                    any(node.count_publishers(t) < n for t, n in subscriptions.items()):
                return
            self._sent = True
            self._pub.publish(String(data=node.get_name()))
            node.get_logger().info('connected; ready')
            self._timer.cancel()
        self._timer = node.create_timer(0.02, check, clock=self.clock)

    def start_when_graph_ready(self, start: Callable[[], None], readers: dict[str, int],
                               before: Callable[[], None] | None = None) -> None:
        """Call ``start`` once, when every expected node is ready and our writers have
        matched ``readers``.  ``before`` runs at every check until then."""
        node, expected, ready = self.node, self.expected_ready, set()
        timer = None

        def check(msg: String | None = None) -> None:
            if msg is not None:
                ready.add(msg.data)
            if timer.is_canceled():
                return
            if before is not None:
                before()
            if expected <= ready and writers_matched(node, readers):
                timer.cancel()
                node.get_logger().info('graph connected; time starts')
                start()
        node.create_subscription(String, topics.READY, check, topics.QOS_LATCHED)
        timer = node.create_timer(0.02, check, clock=self.clock)
        node.get_logger().info(f'waiting for {sorted(expected) or "nobody"} and readers '
                               f'{readers}')
