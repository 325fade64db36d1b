"""Statistics over runs that differ only in their noise seed: mean and 95 % interval."""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ['t_quantile_975', 'mean_ci95', 'seed_statistics']

# Student-t 0.975 quantiles for 1..30 degrees of freedom (scipy.stats.t.ppf(0.975, df));
# above 30 the first Cornish-Fisher term, 1.96 + 2.37 / df, is within 0.1 %.  A table
# keeps scipy.stats out of start-up.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
         2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
         2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t_quantile_975(dof: int) -> float:
    if dof < 1:
        return math.nan
    return _T975[dof - 1] if dof <= len(_T975) else 1.96 + 2.37 / dof


def mean_ci95(values: Sequence[float] | np.ndarray, axis: int = 0
              ) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the 95 % t-interval of the mean, over ``axis``.

    The half-width is NaN for fewer than two values.
    """
    x = np.asarray(values, dtype=float)
    n = x.shape[axis]
    mean = np.mean(x, axis=axis)
    if n < 2:
        return mean, np.full_like(mean, math.nan)
    sd = np.std(x, axis=axis, ddof=1)
    return mean, t_quantile_975(n - 1) * sd / math.sqrt(n)


def _numeric(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    return (isinstance(value, list) and bool(value)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))


def _plain(x: np.ndarray) -> float | list[float] | None:
    values = [None if not math.isfinite(v) else float(v) for v in np.atleast_1d(x)]
    return values if np.ndim(x) else values[0]


def seed_statistics(summaries: Sequence[dict]) -> dict:
    """``{"runs": summaries, "mean": {...}, "ci95": {...}}`` over every numeric key
    (numbers and lists of numbers) that all runs have; ``ci95`` is the half-width of
    the 95 % interval of the mean (None for a single run)."""
    runs = list(summaries)
    mean: dict[str, Any] = {}
    ci95: dict[str, Any] = {}
    if runs:
        for key, value in runs[0].items():
            if not all(_numeric(r.get(key)) for r in runs):
                continue
            if isinstance(value, list) and len({len(r[key]) for r in runs}) != 1:
                continue
            m, h = mean_ci95([r[key] for r in runs])
            mean[key], ci95[key] = _plain(m), _plain(h)
    return {'runs': runs, 'mean': mean, 'ci95': ci95}


def cell_statistics(run_one, jobs: list, seeds_per_cell: int, workers: int) -> list[dict]:
    """Run every job (``run_one(job) -> summary``, forked over ``workers`` processes) and
    give the seed_statistics of each consecutive group of ``seeds_per_cell`` summaries:
    the cells of a results page (scripts/mujoco_results.py, scripts/baselines.py)."""
    from multiprocessing import get_context
    print(f'{len(jobs)} runs on {workers} process(es)...', flush=True)
    if not jobs:
        return []
    if workers > 1:
        with get_context('fork').Pool(workers) as pool:
            summaries = pool.map(run_one, jobs, chunksize=1)
    else:
        summaries = [run_one(job) for job in jobs]
    n = seeds_per_cell
    return [seed_statistics(summaries[i:i + n]) for i in range(0, len(summaries), n)]
