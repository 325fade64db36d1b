"""How a node process tells bringup that its work is done (no rclpy here, so the
supervisor can read it too).

A node writes :data:`DONE_MARKER` and its exit code to its log (stderr) as soon as
every node's log is written and before rclpy is torn down.  rclpy's and Fast DDS's
teardown can hang (``Node.destroy_node`` blocked in ``destroy_when_not_in_use`` holding
the GIL was seen in CI; such hangs are known upstream with no fix in these versions).
A hang after the marker loses nothing, so bringup takes the marker's code and reports
the hang as a counted warning; a node that ends without the marker has failed.
"""
from __future__ import annotations

import re
import signal

__all__ = ['DONE_MARKER', 'EXIT_CONFIG', 'EXIT_CRASH', 'EXIT_OK', 'STACK_DUMP_SIGNAL',
           'done_marker_line', 'read_done_code']

# Exit codes bringup understands.
EXIT_OK, EXIT_CONFIG, EXIT_CRASH = 0, 2, 3

# `kill -USR1 <pid>` makes a node write every thread's stack to its log (faulthandler).
STACK_DUMP_SIGNAL = signal.SIGUSR1

DONE_MARKER = 'rehab-node: work written, exit code'
_DONE_RE = re.compile(re.escape(DONE_MARKER) + r' (-?\d+)$', re.MULTILINE)


def done_marker_line(code: int) -> str:
    return f'{DONE_MARKER} {code}'


def read_done_code(log_text: str) -> int | None:
    """The exit code a node announced when its work was written, or None if it never
    got that far."""
    found = _DONE_RE.findall(log_text)
    return int(found[-1]) if found else None
