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

    def percentile(self, q: float) -> float:
        rank = q / 100.0 * (self._count - 1)
        index = int(np.searchsorted(np.cumsum(self._bins), rank + 1, side='left'))
        return min((index + 0.5) * self.RESOLUTION, self._max)

    def summary(self) -> dict:
        if not self._count:
            return {'p50': None, 'p99': None, 'max': None, 'count': 0}
        return {'p50': self.percentile(50), 'p99': self.percentile(99),
                'max': float(self._max), 'count': int(self._count)}

    def fraction_within(self, low: float, high: float) -> float:
        """Share of the values in [low, high]."""
        if not self._count:
            return math.nan
        lo, hi = int(low / self.RESOLUTION), int(high / self.RESOLUTION)
        return float(self._bins[max(lo, 0):hi + 1].sum() / self._count)
