"""Tier 1: the constant-memory timing statistics the nodes report."""
from __future__ import annotations

import numpy as np
import pytest

from rehab_node_base.node import RunningStats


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
