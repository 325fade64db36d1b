"""A BagSink for unit tests: a bag of /joint_states on the wall clock, no graph."""
from __future__ import annotations

from pathlib import Path


class ListLog:
    """A logger that keeps its lines (warning, error and info alike)."""

    def __init__(self):
        self.lines: list[str] = []

    def warning(self, text, **_kw):
        self.lines.append(text)

    error = info = warning


def unit_sink(bag: Path, **kw):
    from rehab_msgs_py import topics
    from rehab_recording.sink import BagSink
    return BagSink(bag, {'clock': 'wall', 'mode': 'state_feedback'}, [topics.JOINT_STATES],
                   'wall', 1_000_000, kw.pop('compression', 'none'), '', ListLog(),
                   lambda: None, **kw)
