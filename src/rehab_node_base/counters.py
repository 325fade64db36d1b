"""Counters a node reports on /diagnostics and in its log: named events, rejected
messages per topic and deliveries per topic, plus a cheap throttled logger."""
from __future__ import annotations

import math
import threading
import time

__all__ = ['Counters', 'ThrottledLog']


class ThrottledLog:
    """Log at most once per ``period_s`` per key.

    rclpy's own ``throttle_duration_sec`` inspects the caller's frame on every call,
    also when it then suppresses the line, which is too slow for a 2 kHz flood of bad
    messages (issue 10); this check is one clock read and a dict lookup."""

    def __init__(self, logger):
        self.logger = logger
        self._last_s: dict[str, float] = {}   # key -> monotonic [s]

    def due(self, key: str, period_s: float = 1.0) -> bool:
        """Whether ``key`` may log now (and, if so, marks it logged)."""
        now = time.monotonic()
        if now - self._last_s.get(key, -math.inf) < period_s:
            return False
        self._last_s[key] = now
        return True

    def __call__(self, key: str, text, level: str = 'warning', period_s: float = 1.0) -> None:
        """``text``: a str, or a callable making it (formatted only when logged)."""
        if not self.due(key, period_s):
            return
        message = text() if callable(text) else text
        # one call site per severity: rclpy refuses (ValueError) a call site whose
        # severity changes between calls
        if level == 'error':
            self.logger.error(message)
        elif level == 'info':
            self.logger.info(message)
        else:
            self.logger.warning(message)


class Counters:
    """Shared by the executor thread and a node's own loop thread (the wall-clock
    plant counts its commands' rejections), hence the lock around the reason counts."""

    def __init__(self):
        self.counters: dict[str, int] = {}
        self.rejected: dict[str, int] = {}    # topic -> dropped messages
        self.received: dict[str, int] = {}    # topic -> deliveries
        self._lock = threading.Lock()
        self.log: ThrottledLog | None = None  # set once the node's logger exists

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name] = self.counters.get(name, 0) + n

    def get(self, name: str) -> int:
        return self.counters.get(name, 0)

    def reject(self, topic: str, err: Exception) -> None:
        """Count a dropped message, by topic and by reason, and warn (throttled)."""
        with self._lock:
            self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.count(f'rejected.{type(err).__name__}')
        if self.log is not None:
            self.log(f'reject {topic}', lambda: f'dropped message on {topic} '
                     f'({self.rejected[topic]} so far): {err}')

    def snapshot(self) -> tuple[dict[str, int], dict[str, int]]:
        """Copies of (rejected, counters): another thread may add a key meanwhile."""
        with self._lock:
            return dict(self.rejected), dict(self.counters)
