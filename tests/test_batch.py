"""Tier 2: the batched offline engine (BatchLoop) against the single-run loop (ClosedLoop).

ClosedLoop is the tick the graph nodes run (tests/test_graph.py holds the graph to it),
so "run b of a batch is ClosedLoop(cfgs[b])" is the property that makes seed studies,
latency sweeps and the report trustworthy.  Both call the same kernels, the batch on
arrays, whose BLAS products (a (B, 8) GEMM against the single run's GEMV) may round
otherwise: the trajectories agree within TOLERANCE, not bit for bit.  Runs are 0.5 s
(500 ticks): every per-tick code path (observer start, delay pieces, mass change,
safety latch) is reached well within that; one test runs each law for 40 s.
"""
from __future__ import annotations

import functools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from configutil import stack_config
from graphutil import ROOT
from rehab_analysis.stats import mean_ci95, seed_statistics, t_quantile_975
from rehab_closed_loop.batch import BatchConfigError, BatchLoop, run_batch, seed_configs
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.schema import MODES, merge_trees

DURATION_S = 0.3
NONDETERMINISTIC = {'wall_time_s', 'real_time_factor'}
TOLERANCE = 1e-9          # absolute, every logged value (rad, rad/s, N m)


# every batch test's runs: short, a mass change within them, seed 0, no position noise
BATCH_RUN = {'/**': {'scenarios': {'mass_change': {'mass_change_time_s': 0.15}},
                     'safety': {'position_limit_rad': [1.0, 1.0]}},
             'plant': {'seed': 0, 'position_noise_std_rad': 0.0}}
config = functools.partial(stack_config, BATCH_RUN, duration_s=DURATION_S, settle_s=0.1,
                           gains='paper', latency_ms=0.0, network='paper')


def seeded(seed: int, **plant) -> dict:
    """The plant section of a run with this seed (and other plant keys)."""
    return {'seed': seed, **plant}


def position_limit(q_rad: float) -> dict:
    return {'safety': {'position_limit_rad': [q_rad, q_rad]}}


def assert_same_as_single_runs(cfgs):
    trajs, summaries = BatchLoop(cfgs).run()
    assert len(trajs) == len(summaries) == len(cfgs)
    for b, cfg in enumerate(cfgs):
        ref_traj, ref_summary = ClosedLoop(cfg).run()
        for name, values in ref_traj.as_dict().items():
            got = getattr(trajs[b], name)
            if values.dtype == bool:        # saturated ticks: the same ticks
                assert np.array_equal(values, got), (b, name)
            else:                           # NaN rows (faulted ticks) as in the single run
                assert_allclose(got, values, rtol=0.0, atol=TOLERANCE, equal_nan=True,
                                err_msg=f'run {b}, {name}')
        assert_summaries_close(summaries[b], ref_summary)
    # without trajectories the batch logs only what the summaries read: the same summaries
    none, lean = BatchLoop(cfgs).run(keep_trajectories=False)
    assert none is None
    assert [strip(x) for x in lean] == [strip(x) for x in summaries]
    return trajs, summaries


def assert_summaries_close(got: dict, expected: dict) -> None:
    """The same keys and flags, numbers within TOLERANCE."""
    got, expected = json.loads(strip(got)), json.loads(strip(expected))
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        if isinstance(value, (bool, str)) or value is None:
            assert got[key] == value, key
        elif isinstance(value, (int, float, list)) and not _nested(value):
            assert_allclose(np.array(got[key], dtype=float), np.array(value, dtype=float),
                            rtol=0.0, atol=TOLERANCE, equal_nan=True, err_msg=key)
        else:
            assert got[key] == value, key


def _nested(value) -> bool:
    return isinstance(value, list) and any(isinstance(x, (list, dict, str)) or x is None
                                           for x in value)


def strip(summary: dict) -> str:
    """The summary without its timing, as JSON text (so NaN equals NaN)."""
    return json.dumps({k: v for k, v in summary.items() if k not in NONDETERMINISTIC})


@pytest.mark.parametrize('mode', MODES)
def test_batch_of_one_is_the_single_run(mode):
    assert_same_as_single_runs([config(mode=mode)])


@pytest.mark.slow            # six 40 s runs: make test, not the quick make check
@pytest.mark.parametrize('mode', MODES)
def test_a_40_s_batch_stays_within_the_tolerance_of_its_single_runs(mode):
    # the paper's run length: rounding differences must not grow over the run
    cfgs = [config(mode=mode, duration_s=40.0, plant=seeded(seed)) for seed in (0, 1)]
    trajs, _ = BatchLoop(cfgs).run()
    for cfg, traj in zip(cfgs, trajs, strict=True):
        single, _ = ClosedLoop(cfg).run()
        for name in ('position_rad', 'velocity_radps', 'torque_nm', 'weight_norm'):
            assert_allclose(getattr(traj, name), getattr(single, name), rtol=0.0,
                            atol=TOLERANCE, equal_nan=True, err_msg=name)


@pytest.mark.parametrize('mode', MODES)
def test_each_run_of_a_mixed_batch_is_its_single_run(mode):
    # seeds, gains, a latency with a sub-tick remainder, a mass change, a step, and
    # position noise in one batch
    assert_same_as_single_runs([
        config(mode=mode), config(mode=mode, plant=seeded(7)),
        config(mode=mode, scenario='mass_change', plant=seeded(1), gains='deployment',
               latency_ms=1.3),
        config(mode=mode, scenario='step', plant=seeded(2, position_noise_std_rad=1e-4),
               latency_ms=0.5)])


@pytest.mark.parametrize('mode', ['state_feedback', 'output_feedback'])
@pytest.mark.parametrize('size', [1, 3])
def test_learning_profile_batches_are_their_single_runs(mode, size):
    # the grid network (scaled inputs, eta^2 != 1, unequal ||mu||^2) at B = 1 and B > 1
    assert_same_as_single_runs([config(mode=mode, plant=seeded(seed), network='learning',
                                       gains='deployment') for seed in range(size)])


def test_runs_with_their_own_gamma_and_sigma_are_their_single_runs():
    # a weight decay per run and joint (the seed batches share one factor)
    other = config({'controller': {'nn': {'paper': {'sigma': [0.5, 0.02],
                                                    'gamma': [10.0, 40.0]}}}})
    assert_same_as_single_runs([config(), other])


def test_end_stop_contact_in_a_batch_is_its_single_run():
    # stops at +-0.05 rad: the step to 0.14 rad presses joint 2 into its stop (contact in
    # the RK4 stages), a second run with the stops out of reach
    near = {'upper_rad': [0.05, 0.05], 'lower_rad': [-0.05, -0.05]}
    cfgs = [config(mode='state_feedback', scenario='step', plant=seeded(seed, end_stops=stops))
            for seed, stops in ((0, near), (1, {}))]
    single = ClosedLoop(cfgs[0])
    single.run()
    assert single.plant.arm(0.0).contact_evaluations > 0
    assert_same_as_single_runs(cfgs)


def test_a_safety_stop_in_one_run_leaves_the_others_alone():
    # q_limit 0.1 rad: the step to 0.14 rad trips it, the circle does not
    cfgs = [config(mode='state_feedback', shared=position_limit(0.15)),
            config(mode='state_feedback', scenario='step', shared=position_limit(0.1))]
    batch = BatchLoop(cfgs)
    trajs, summaries = batch.run()
    assert batch.stop_reason[0] is None
    assert batch.stop_reason[1].startswith('controller: joint')
    assert batch.stopped_ticks[1] > 0 and batch.stopped_ticks[0] == 0
    # the default category-1 stop holds the arm against gravity (not 0 N m)
    assert trajs[1].torque_nm[-1, 0] > 5.0
    assert_same_as_single_runs(cfgs)
    # and category 0 cuts the torque, in the batch as in the single run
    cat0 = [config(mode='state_feedback', scenario='step',
                   shared=merge_trees(position_limit(0.1), {'safety': {'stop': {'category': 0}}}))]
    trajs, _ = assert_same_as_single_runs(cat0)
    assert np.all(trajs[0].torque_nm[-1] == 0.0)


def test_seed_configs_change_only_the_seed():
    cfg = config()
    cfgs = seed_configs(cfg, [3, 4])
    assert [c.plant.seed for c in cfgs] == [3, 4]
    assert cfgs[0].run == cfg.run and cfgs[0].controller is cfg.controller
    trajs, _ = BatchLoop(cfgs).run()
    assert not np.array_equal(trajs[0].force_n, trajs[1].force_n)


def test_batch_refuses_runs_that_differ_in_the_law():
    with pytest.raises(BatchConfigError, match='run.mode must be the same'):
        BatchLoop([config(), config(mode='state_feedback')])


# ------------------------------------------------------------------------ statistics
def test_mean_ci95_matches_a_hand_computed_interval():
    # x = 1, 2, 3, 4: mean 2.5, sd = sqrt(5/3) = 1.2910, t(0.975, 3) = 3.182
    mean, half = mean_ci95([1.0, 2.0, 3.0, 4.0])
    assert mean == pytest.approx(2.5)
    assert half == pytest.approx(3.182 * math.sqrt(5.0 / 3.0) / 2.0)
    assert t_quantile_975(1) == 12.706
    assert t_quantile_975(99) == pytest.approx(1.984, abs=2e-3)   # scipy: 1.9842
    assert math.isnan(mean_ci95([1.0])[1])


def test_seed_statistics_cover_numbers_and_lists_but_not_flags():
    runs = [{'mode': 'x', 'stable': True, 'ticks': 10, 'rms': [1.0, 3.0], 'v': None},
            {'mode': 'x', 'stable': False, 'ticks': 10, 'rms': [3.0, 5.0], 'v': None}]
    stats = seed_statistics(runs)
    assert stats['runs'] == runs
    assert stats['mean'] == {'ticks': 10.0, 'rms': [2.0, 4.0]}
    assert stats['ci95']['rms'] == pytest.approx([12.706 * math.sqrt(2.0) / math.sqrt(2.0)] * 2)
    assert stats['ci95']['ticks'] == 0.0


# ------------------------------------------------------------------------ simulate.py
def _simulate(tmp_path, *args):
    out = tmp_path / 'summary.json'
    result = subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'simulate.py'), '--duration', '0.3',
         '--settle', '0.1', '--quiet', '--summary-json', str(out), *args],
        capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    return json.loads(out.read_text())


def test_simulate_seeds_writes_runs_mean_and_interval(tmp_path):
    stats = _simulate(tmp_path, '--seed', '5', '--seeds', '3')
    assert set(stats) == {'runs', 'mean', 'ci95'}
    assert len(stats['runs']) == 3
    single = _simulate(tmp_path, '--seed', '6')
    assert set(single) == set(stats['runs'][1])          # same keys as a single run
    assert_summaries_close(stats['runs'][1], single)      # seed 6 is run 1 of the batch
    rms = np.array([r['rms_error_rad'] for r in stats['runs']])
    assert stats['mean']['rms_error_rad'] == pytest.approx(list(rms.mean(axis=0)))
    assert 'stable' not in stats['mean']


@pytest.mark.slow            # a Dask cluster of processes
def test_a_batch_split_over_two_processes_gives_the_same_runs():
    """simulate.py --workers 2: two batches on a Dask LocalCluster (rehab_sweep)."""
    from rehab_sweep.execute import run_split_batch
    cfgs = seed_configs(config(mode='state_feedback'), [0, 1, 2])
    _, one = run_batch(cfgs)
    trajs, two = run_split_batch(cfgs, workers=2)
    for a, b in zip(one, two, strict=True):     # batches of 2 + 1 round as a batch of 3
        assert_summaries_close(a, b)
    assert len(trajs) == 3
    assert np.array_equal(trajs[2].position_rad, BatchLoop(cfgs[2:]).run()[0][0].position_rad)
    assert run_split_batch(cfgs, workers=2, keep_trajectories=False)[0] is None
