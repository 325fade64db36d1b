"""Tier 1: the constant-memory timing statistics the nodes report."""
from __future__ import annotations

import numpy as np
import pytest

from rehab_node_base.running_stats import RunningStats


def test_percentiles_match_numpy_to_one_bin():
    rng = np.random.default_rng(1)
    values = rng.gamma(4.0, 0.25, size=20_000)          # ~1 ms with a long tail
    stats = RunningStats()
    for v in values:
        stats.add(float(v))
    s = stats.summary()
    assert s['count'] == values.size
    assert s['max'] == values.max()                       # exact
    assert s['p50'] == pytest.approx(np.percentile(values, 50), abs=0.011)
    assert s['p99'] == pytest.approx(np.percentile(values, 99), abs=0.011)


def test_fraction_within_counts_the_band():
    stats = RunningStats()
    for v in (0.2, 0.9, 1.0, 1.1, 1.4, 2.0, 30.0):
        stats.add(v)
    assert stats.fraction_within(0.5, 1.5) == pytest.approx(4 / 7)


def test_values_beyond_the_limit_are_counted_and_the_max_stays_exact():
    stats = RunningStats(limit=10.0)
    stats.add(1.0)
    stats.add(500.0)
    assert stats.summary()['max'] == 500.0
    assert stats.summary()['count'] == 2


def test_empty_stats_report_none():
    assert RunningStats().summary() == {'p50': None, 'p99': None, 'max': None, 'count': 0}


def test_percentiles_equal_the_full_histogram_cumsum():
    """summary() sums the histogram only up to the maximum's bin (speed): the result is
    that of the whole histogram, for values below 0, within and beyond the limit."""
    rng = np.random.default_rng(0)
    for data in (rng.normal(1, 0.5, 50), rng.exponential(3, 300), rng.normal(-2, 1, 20),
                 rng.uniform(0, 3000, 30), np.array([5.0])):
        stats = RunningStats(limit=1000.0, resolution=0.01)
        for v in data:
            stats.add(float(v))
        full = np.cumsum(stats._bins)
        for q in (0, 10, 50, 90, 99, 100):
            rank = q / 100.0 * (len(stats) - 1)
            index = int(np.searchsorted(full, rank + 1, side='left'))
            assert stats.percentile(q) == min((index + 0.5) * 0.01, float(data.max()))
        s = stats.summary()
        assert (s['p50'], s['p99']) == (stats.percentile(50), stats.percentile(99))
