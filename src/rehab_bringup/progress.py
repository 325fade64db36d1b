"""A one-line progress display for long runs (stderr, overwritten in a terminal)."""
from __future__ import annotations

import sys
import time

__all__ = ['Progress', 'RateFromFirstTick', 'TickProgress', 'progress_text']

BAR_WIDTH = 24


def progress_text(sim_s: float, total_s: float, rtf: float | None = None,
                  error_rad: float | None = None, label: str = '') -> str:
    """``[#####-----]  20.8 %  t =   8.33 / 40.0 s  RTF  1.02x  |z1| 8.8e-04 rad``.

    The one format of every progress line (offline runs and the graph); ``rtf`` None
    while there is no rate yet, ``error_rad`` None when there is no error to show.
    """
    share = min(max(sim_s / total_s, 0.0), 1.0) if total_s > 0 else 0.0
    filled = int(round(share * BAR_WIDTH))
    bar = '#' * filled + '-' * (BAR_WIDTH - filled)
    rate = 'RTF   -- ' if rtf is None else f'RTF {rtf:5.2f}x'
    error = '' if error_rad is None else f'  |z1| {error_rad:.1e} rad'
    return (f'{label}[{bar}] {100 * share:5.1f} %  t = {sim_s:6.2f} / {total_s:.1f} s  '
            f'{rate}{error}')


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
        rtf = sim_s / wall if wall > 0 else None
        line = progress_text(sim_s, self.total_s, rtf, error_rad, self.label) + extra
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


class TickProgress:
    """The graph's progress line, written only when the plant's tick has moved on.

    The graph reports its tick at 1 Hz; printing the same tick twice would show the same
    time with a different real-time factor.  ``line(tick, now_s, error_rad)`` returns the
    new line, or None while the tick is the one already shown.
    """

    def __init__(self, dt_s: float, total_ticks: int, label: str = ''):
        self.dt_s, self.total_ticks, self.label = dt_s, total_ticks, label
        self.rate = RateFromFirstTick(dt_s)
        self.shown_tick: int | None = None

    def line(self, tick: int, now_s: float, error_rad: float | None = None) -> str | None:
        if tick == self.shown_tick:
            return None
        self.shown_tick = tick
        rtf = self.rate.update(tick, now_s)
        return progress_text(tick * self.dt_s, self.total_ticks * self.dt_s, rtf, error_rad,
                             self.label)
