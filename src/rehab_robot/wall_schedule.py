"""The robot side's wall-clock schedule: absolute deadlines, missed ticks, period stats.

No rclpy: the clock and the sleep are passed in, so tier-1 tests drive it with a
fake clock.  Like ros2_control's controller manager loop, tick k is due at
``origin + k dt`` (next += dt), so a late wake-up never shifts later ticks.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

from rehab_node_base.running_stats import RunningStats

__all__ = ['WallSchedule', 'Wake']


class Wake(NamedTuple):
    slot: int            # the tick whose sample is due now (>= the tick waited for)
    period_ms: float     # since the previous wake-up [ms]; NaN at the first
    late_ns: int         # wake-up time minus the deadline [ns]


class WallSchedule:
    """Sleep to absolute deadlines and account for what went wrong.

    Parameters
    ----------
    dt_ns : int
        Period [ns].
    last_tick : int
        The highest tick index of the run; ``slot`` never exceeds it.
    now_ns : callable
        Monotonic clock [ns] (``time.monotonic_ns``).
    sleep_s : callable
        Sleep for a duration [s] (``time.sleep``; Python >= 3.11 sleeps with
        clock_nanosleep on CLOCK_MONOTONIC).
    spin_ns : int
        Sleep until this long before the deadline, then busy-wait the rest: a
        sharper wake-up for the price of CPU (0: plain sleep).
    """

    def __init__(self, dt_ns: int, last_tick: int,
                 now_ns: Callable[[], int] = time.monotonic_ns,
                 sleep_s: Callable[[float], None] = time.sleep, spin_ns: int = 0):
        if dt_ns <= 0:
            raise ValueError(f'dt_ns: expected > 0, got {dt_ns}')
        self.dt_ns = int(dt_ns)
        self.last_tick = int(last_tick)
        self.late_limit_ns = self.dt_ns // 2   # a wake-up half a period late is a miss
        self.spin_ns = int(spin_ns)
        self._now, self._sleep = now_ns, sleep_s
        self.origin_ns: int | None = None
        self._last_wake: int | None = None
        self.period = RunningStats()          # wake-to-wake [ms]
        self.deadline_misses = 0
        self.ticks_skipped = 0                # slots passed over by a late wake-up

    def start(self) -> int:
        """Tick 0 is now; return its monotonic time [ns]."""
        self.origin_ns = self._last_wake = self._now()
        return self.origin_ns

    def due_ns(self, tick: int) -> int:
        return self.origin_ns + tick * self.dt_ns

    def wait_for(self, tick: int) -> Wake:
        """Sleep until ``tick`` is due; say which slot it is when we wake."""
        if self.origin_ns is None:
            raise RuntimeError('WallSchedule.wait_for before start()')
        due = self.due_ns(tick)
        now = self._now()
        if due - now > self.spin_ns:
            self._sleep((due - now - self.spin_ns) * 1e-9)
        while self.spin_ns and self._now() < due:
            pass
        wake = self._now()
        period_ms = math.nan
        if self._last_wake is not None:
            period_ms = (wake - self._last_wake) * 1e-6
            self.period.add(period_ms)
        self._last_wake = wake
        late = wake - due
        if late > self.late_limit_ns:
            self.deadline_misses += 1
        slot = min((wake - self.origin_ns) // self.dt_ns, self.last_tick)
        slot = max(slot, tick)
        self.ticks_skipped += slot - tick
        return Wake(int(slot), period_ms, int(late))
