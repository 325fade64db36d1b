"""A node's run log for bringup: the per-tick log, written in chunks as the run
goes (``<node>.chunks/``, rehab_node_base.tick_log), any end-of-run arrays (.npz),
the final statistics (.json) with its counters and safety events, and the latched
end-of-run message."""
from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rehab_node_base.tick_log import TickLog

__all__ = ['RunLog', 'rss_kb']


def rss_kb() -> int:
    """Resident set size of this process [KiB] (Linux)."""
    try:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') // 1024
    except OSError:
        return -1


class RunLog:
    """``event_time_s``: the run time [s] of an event the node records now (nan:
    unknown); ``extra``: statistics every node adds (counters, decoders)."""

    def __init__(self, name: str, log_dir: str, event_time_s: Callable[[], float],
                 extra: Callable[[], dict], append: bool = False):
        self.name = name
        self.path = Path(log_dir) / f'{name}.npz' if log_dir else None
        self.event_time_s, self.extra = event_time_s, extra
        self.append = append            # a respawned process: keep the chunks written
        self.events: list[dict] = []    # record_event (nodes without a safety side)
        self.rss_kb_start = rss_kb()
        self.ticks_log: TickLog | None = None

    def tick_log(self, ticks: int, columns: dict[str, tuple[tuple, type]]) -> TickLog:
        """The node's per-tick log (one per node), chunked to ``<node>.chunks/``."""
        directory = None if self.path is None else self.path.with_suffix('.chunks')
        self.ticks_log = TickLog(directory, ticks, columns, append=self.append)
        return self.ticks_log

    def record_event(self, kind: str, reason: str) -> None:
        """A safety event for the summary's ``safety.events``, at :attr:`event_time_s`."""
        self.events.append({'t_s': self.event_time_s(), 'kind': kind, 'reason': reason})

    def write(self, arrays: dict[str, np.ndarray], stats: dict) -> None:
        """The end of the run: the tick log's last chunks, ``arrays`` (end-of-run
        values, not per tick; none: no .npz) and the statistics."""
        tick_log = {}
        if self.ticks_log is not None:
            self.ticks_log.close()
            tick_log = {'tick_log': self.ticks_log.report()}
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if arrays:
            tmp = self.path.with_suffix('.tmp.npz')
            np.savez(tmp, **arrays)
            os.replace(tmp, self.path)
        # a safety side's events (stats) and the node's own, in time order
        stats = dict(stats)       # the caller may send the same stats on (run_info)
        events = sorted([*self.events, *stats.pop('safety_events', [])],
                        key=lambda e: e['t_s'] if e['t_s'] == e['t_s'] else math.inf)
        stats = {'node': self.name, **self.extra(), 'safety_events': events,
                 'rss_kb_start': self.rss_kb_start, 'rss_kb_end': rss_kb(), **tick_log,
                 **stats}
        self.path.with_suffix('.json').write_text(json.dumps(stats, indent=2, default=float))


def publish_latched(publisher, logger, text: str, wait_s: float = 1.0) -> None:
    """Send a String on a latched topic at the end of a run and wait for the acks,
    so a recorder has it in the bag.  After a signal rclpy may have shut the context
    down and nothing can be sent: a warning, not a crash."""
    from rclpy.duration import Duration
    from std_msgs.msg import String
    try:
        publisher.publish(String(data=text))
        publisher.wait_for_all_acked(Duration(seconds=wait_s))
    except Exception as err:  # rclpy raises RCLError subclasses here
        logger.warning(f'{publisher.topic_name} not sent: {err}')
