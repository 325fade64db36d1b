"""A one-line progress display for long runs (stderr, overwritten in a terminal)."""
from __future__ import annotations

import sys
import time

__all__ = ['Progress', 'RateFromFirstTick']


class Progress:
    def __init__(self, total_s: float, label: str = '', stream=sys.stderr):
        self.total_s = total_s
        self.label = label
        self.stream = stream
        self.start = time.perf_counter()
        self.tty = stream.isatty()
        self._last_line = -1.0

    def update(self, sim_s: float, error_rad: float | None = None, extra: str = '') -> None:
        wall = time.perf_counter() - self.start
        if not self.tty and wall - self._last_line < 5.0 and sim_s < self.total_s:
            return   # in a log file: one line every 5 s is enough
        self._last_line = wall
        rtf = sim_s / wall if wall > 0 else float('inf')
        err = '' if error_rad is None else f'  |z1| {error_rad:.2e} rad'
        line = (f'{self.label}t = {sim_s:6.2f} / {self.total_s:.1f} s  '
                f'({100 * sim_s / self.total_s:5.1f} %)  RTF {rtf:5.2f}x{err}{extra}')
        if self.tty:
            self.stream.write('\r' + line + '\x1b[K')
        else:
            self.stream.write(line + '\n')
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


class RateFromFirstTick:
    """Real-time factor of a graph run, counted from the first tick seen (not start-up).

    ``update(tick, now_s)`` takes the plant's tick count and a monotonic time [s]; the
    first call with ``tick > 0`` sets the origin, later calls return
    (tick - tick0) * dt_s / (now_s - now0), or None while there is nothing to divide.
    """

    def __init__(self, dt_s: float):
        self.dt_s = dt_s
        self.origin: tuple[int, float] | None = None

    def update(self, tick: int, now_s: float) -> float | None:
        if self.origin is None:
            if tick > 0:
                self.origin = (tick, now_s)
            return None
        tick0, t0 = self.origin
        if tick <= tick0 or now_s <= t0:
            return None
        return (tick - tick0) * self.dt_s / (now_s - t0)
