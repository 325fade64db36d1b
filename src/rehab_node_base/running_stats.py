"""Percentiles of a timing signal in constant memory (no rclpy)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ['RunningStats']


class RunningStats:
    """Percentiles of a timing signal in constant memory (for long soaks).

    Values go into bins of ``resolution`` up to ``limit`` (defaults: 0.01 ms bins up
    to 1 s); the maximum is kept exactly.  p50/p99 are exact to one bin, far below
    the jitter they describe.
    """

    def __init__(self, limit: float = 1000.0, resolution: float = 0.01):
        self.RESOLUTION = resolution
        self._bins = np.zeros(int(limit / resolution) + 2, dtype=np.int64)
        self._count = 0
        self._max = -math.inf
        self._last = math.nan

    def add(self, value: float) -> None:
        index = int(value / self.RESOLUTION)
        self._bins[min(max(index, 0), len(self._bins) - 1)] += 1
        self._count += 1
        self._last = value
        if value > self._max:
            self._max = value

    def __len__(self) -> int:
        return self._count

    @property
    def last(self) -> float:
        return self._last

    def _cumulative(self) -> np.ndarray:
        """Cumulative counts up to the bin of the maximum: every value is at or below
        it, so the rest is flat (and summing 100 000 bins took milliseconds, at 1 Hz,
        inside the nodes' 1 kHz loops)."""
        top = min(max(int(self._max / self.RESOLUTION), 0), len(self._bins) - 1)
        return np.cumsum(self._bins[:top + 1])

    def percentile(self, q: float, cumulative: np.ndarray | None = None) -> float:
        rank = q / 100.0 * (self._count - 1)
        c = self._cumulative() if cumulative is None else cumulative
        index = int(np.searchsorted(c, rank + 1, side='left'))
        return min((index + 0.5) * self.RESOLUTION, self._max)

    def summary(self) -> dict:
        if not self._count:
            return {'p50': None, 'p99': None, 'max': None, 'count': 0}
        c = self._cumulative()
        return {'p50': self.percentile(50, c), 'p99': self.percentile(99, c),
                'max': float(self._max), 'count': int(self._count)}

    def fraction_within(self, low: float, high: float) -> float:
        """Share of the values in [low, high]."""
        if not self._count:
            return math.nan
        lo, hi = int(low / self.RESOLUTION), int(high / self.RESOLUTION)
        return float(self._bins[max(lo, 0):hi + 1].sum() / self._count)
