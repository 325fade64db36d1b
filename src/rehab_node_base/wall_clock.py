"""A node's wall clock: system time that does not step (no rclpy).

The robot side stamps sample k with ``origin + k dt``: the system time when its time
started, then its monotonic schedule.  Its stamps therefore never follow a step of
the system clock (an NTP correction, ±1 s).  A node that compared them with the
system clock itself would, after a step larger than ``safety.stamp_window_s``, find
every sample far from its clock and refuse it, and the measurement watchdog would
stop the session.  So every comparison a node makes on the wall clock reads
:func:`wall_ns`: the system time read once in this process (:data:`WALL`), advanced
by the monotonic clock (which NTP slews but never steps).  Ages of a node's own
instants are measured on the monotonic clock directly (``time.monotonic_ns``).

:func:`system_ns` is the system time itself, read only to anchor :data:`WALL` and
to notice a step (:meth:`SteadyWall.step_ns`).

Test seam (documented in docs/reference/clocks.md): ``REHAB_TEST_CLOCK_STEP=S@A``
makes :func:`system_ns` read S seconds more (or less) once A seconds have passed
since this module was imported, as if the system clock had stepped then.  Only
what reads it sees the step: not rclpy's clock, not DDS's receive times.
"""
from __future__ import annotations

import os
import time

__all__ = ['CLOCK_STEP_NS', 'STEP_ENV', 'StepWatch', 'SteadyWall', 'WALL', 'system_ns',
           'wall_ns', 'parse_step']

# a change of the system clock's offset from ours within 1 s larger than this is a step
CLOCK_STEP_NS = 100_000_000

STEP_ENV = 'REHAB_TEST_CLOCK_STEP'


def parse_step(text: str) -> tuple[int, int] | None:
    """``'S@A'`` (seconds, e.g. ``'+1.0@8'``) -> (step ns, after ns); '' -> None."""
    if not text:
        return None
    try:
        step, after = text.split('@')
        return int(round(float(step) * 1e9)), int(round(float(after) * 1e9))
    except ValueError:
        raise ValueError(f'{STEP_ENV}: expected STEP_S@AFTER_S (e.g. +1.0@8), '
                         f'got {text!r}') from None


_STEP = parse_step(os.environ.get(STEP_ENV, ''))
_IMPORTED_NS = time.monotonic_ns()


def system_ns() -> int:
    """The system time [ns since the epoch] (``time.time_ns``, and the test's step)."""
    now = time.time_ns()
    if _STEP is not None and time.monotonic_ns() - _IMPORTED_NS >= _STEP[1]:
        now += _STEP[0]
    return now


class SteadyWall:
    """Wall time [ns since the epoch] anchored to the system time once, then
    advanced by the monotonic clock."""

    def __init__(self):
        self.anchor_monotonic_ns = time.monotonic_ns()
        self.anchor_ns = system_ns()

    def now_ns(self) -> int:
        return self.anchor_ns + time.monotonic_ns() - self.anchor_monotonic_ns

    def step_ns(self) -> int:
        """How far the system clock has moved from this one since the anchor (a step,
        or slow drift under NTP's slewing)."""
        return system_ns() - self.now_ns()


WALL = SteadyWall()       # one per process: every node of a composed process agrees


def wall_ns() -> int:
    """This process's wall clock [ns since the epoch]; never steps."""
    return WALL.now_ns()


class StepWatch:
    """Names a step of the system clock (> CLOCK_STEP_NS since the last look, once a
    second on ``node``'s steady timer): it changes nothing, but the operator should
    know (counted as ``system_clock_steps``)."""

    def __init__(self, node):
        self.node = node
        self._offset_ns = WALL.step_ns()
        node.create_timer(1.0, self.look, clock=node.steady)

    def look(self) -> None:
        offset = WALL.step_ns()
        step, self._offset_ns = offset - self._offset_ns, offset
        if abs(step) > CLOCK_STEP_NS:
            self.node.counts.count('system_clock_steps')
            self.node.get_logger().warning(
                f'the system clock stepped by {step * 1e-9:+.3f} s; this node measures on '
                f'its own wall clock (monotonic), which did not')
