"""Tier 2: ClosedLoop.run on plain floats (the NN laws' path) against tick(), the steps the
graph nodes run on arrays, to the last bit.

run() calls the components' ``*_values`` methods (plant, observer, law, controller, delay),
which their array methods wrap; tick() composes the array methods as the nodes do.  Every
per-tick path is reached within 0.5 s: observer start, delay pieces (latency 1.3 ms), mass
change, position noise, saturation, a safety stop, the learning profile's projection and
input scaling, and the robust-term variants.
"""
from __future__ import annotations

import numpy as np
import pytest

from rehab_closed_loop.loop import ClosedLoop, trajectory_from_records
from rehab_config.schema import load_config

NN_MODES = ('state_feedback', 'output_feedback')


def config(mode, scenario='circle', latency_ms=0.0, position_noise=0.0, q_limit=1.0,
           network='paper', gains='paper', controller=None):
    overrides = {
        '/**': {'run': {'mode': mode, 'scenario': scenario, 'duration_s': 0.5,
                        'settle_s': 0.1, 'gains': gains, 'latency_ms': latency_ms,
                        'network': network},
                'scenarios': {'mass_change': {'mass_change_time_s': 0.25}},
                'safety': {'position_limit_rad': [q_limit, q_limit]}},
        'plant': {'seed': 7, 'position_noise_std_rad': position_noise}}
    if controller:
        overrides['controller'] = controller
    return load_config(overrides=overrides)


def tick_by_tick(cfg):
    loop = ClosedLoop(cfg)
    return trajectory_from_records([loop.tick() for _ in range(cfg.ticks)]), loop


CASES = {
    'circle': {},
    'mass change, latency 1.3 ms, position noise': dict(
        scenario='mass_change', latency_ms=1.3, position_noise=1e-4),
    'learning profile': dict(network='learning', gains='deployment', latency_ms=0.4),
    'safety stop': dict(q_limit=0.05),
    'step': dict(scenario='step', gains='deployment'),
    'bounded robust term with a boundary layer': dict(
        controller={'robust': {'term': 'bounded', 'sign': 'boundary_layer'}}),
}


@pytest.mark.parametrize('mode', NN_MODES)
@pytest.mark.parametrize('case', CASES)
def test_run_on_values_is_tick_by_tick_to_the_last_bit(mode, case):
    cfg = config(mode, **CASES[case])
    loop = ClosedLoop(cfg)
    assert loop.runs_on_values
    traj, _ = loop.run()
    expected, reference_loop = tick_by_tick(cfg)
    for name, values in expected.as_dict().items():
        assert np.array_equal(values, getattr(traj, name), equal_nan=True), name
    # the components end in the same state
    assert np.array_equal(loop.controller.law.weight_rows,
                          reference_loop.controller.law.weight_rows)
    assert loop.plant.state_values == reference_loop.plant.state_values
    assert loop.controller.saturated_ticks == reference_loop.controller.saturated_ticks
    assert loop.safety.events == reference_loop.safety.events


def test_the_safety_stop_case_stops_and_saturates():
    """The 'safety stop' case reaches the paths it is there for."""
    traj, _ = ClosedLoop(config('output_feedback', q_limit=0.05)).run()
    assert np.isnan(traj.weight_norm[:, 0]).any()      # stopped ticks: no law output
    assert not np.isnan(traj.torque_nm).any()          # the stop's torque is sent


def test_model_based_law_runs_tick_by_tick():
    assert not ClosedLoop(config('model_based')).runs_on_values


def test_progress_gets_the_tick_record_of_its_tick():
    cfg = config('output_feedback')
    seen = []
    traj, _ = ClosedLoop(cfg).run(progress=lambda k, n, rec: seen.append((k, n, rec)),
                                  progress_every=100)
    assert [k for k, _, _ in seen] == [100, 200, 300, 400, 500]
    k, n, rec = seen[-1]
    assert n == cfg.ticks and rec.measurement.tick == k - 1
    assert np.array_equal(rec.true_position_rad, traj.position_rad[k - 1])
    assert np.array_equal(rec.result.torque_nm, traj.torque_nm[k - 1])
    assert np.array_equal(rec.result.law.weight_norm, traj.weight_norm[k - 1])
