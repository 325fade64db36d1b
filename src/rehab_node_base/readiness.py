"""When a node may run: at activation, its writers have matched their readers and
its subscriptions see their publishers.

bringup's lifecycle manager activates the nodes in dependency order, the plant last
(time starts at its activation), so every other node is running by then.  What the
order alone cannot give is the DDS match: discovery is asymmetric, and a node's
writer may not have matched a reader the graph already lists, so a volatile sample
sent then is lost: the lockstep then waits forever for sample 0's answer (seen
before this wait existed; rehab_bringup.nodes.graph_readers).  So each activation
waits, bounded, for its own writers' match counts (``runtime.expect_readers``, from
bringup, which knows the graph)."""
from __future__ import annotations

import time
from collections.abc import Callable

from rehab_config.errors import ConfigError
from rehab_node_base.managed import ActivationRefused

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


class Readiness:
    def __init__(self, node, rt):
        self.node = node
        self.timeout_s = rt.ready_timeout_s
        self.activation_wait = rt.activation_wait
        # topic -> readers our writer of it must match before we run (bringup)
        self.expected_readers = parse_readers(rt.expect_readers)

    def missing(self, publishers: dict[str, int], subscriptions: dict[str, int]) -> list[str]:
        node = self.node
        pubs = {t: max(n, self.expected_readers.get(t, 0)) for t, n in publishers.items()}
        out = [f'{t}: {m} of {n} readers' for t, n in pubs.items()
               if (m := matched_readers(node, t)) < n]
        return out + [f'{t}: no publisher' for t, n in subscriptions.items()
                      if node.count_publishers(t) < n]

    def when_connected(self, publishers: dict[str, int], subscriptions: dict[str, int],
                       then: Callable[[], None], every: Callable[[], None] | None = None) -> None:
        """:meth:`when` ``publishers`` (topic of one of ours -> readers it needs at
        least, more if ``runtime.expect_readers`` says so) and ``subscriptions`` (topic
        -> publishers) are connected."""
        self.when(lambda: self.missing(publishers, subscriptions), then, every)

    def when(self, missing: Callable[[], list[str]], then: Callable[[], None],
             every: Callable[[], None] | None = None,
             on_timeout: Callable[[list[str]], None] | None = None) -> None:
        """Call ``then`` once ``missing()`` is empty; ``every`` runs at each check (the
        plant counts early commands).  Managed by bringup, this blocks the activation
        (bounded by ``runtime.ready_timeout_s``; then ``on_timeout(missing)``, or
        ActivationRefused naming what is missing), so the manager activates the next
        node only once this one is connected.  Run alone (``runtime.autostart``) or
        against a driver that already publishes (``runtime.activation_wait`` false), a
        timer checks, as long as it takes, and the executor keeps taking samples."""
        if self.node.autostart or not self.activation_wait:
            timer = None

            def check() -> None:
                if every is not None:
                    every()
                if not timer.is_canceled() and not missing():
                    timer.cancel()
                    self.node.get_logger().info('connected')
                    then()
            timer = self.node.create_timer(0.02, check, clock=self.node.steady)
            return
        deadline = time.monotonic() + self.timeout_s
        while left := missing():
            if time.monotonic() > deadline:
                if on_timeout is None:
                    raise ActivationRefused(f'not connected after {self.timeout_s:g} s: '
                                            f'{left}')
                on_timeout(left)
                break
            if every is not None:
                every()
            time.sleep(0.01)
        self.node.get_logger().info('connected' if not left else f'running without {left}')
        then()
