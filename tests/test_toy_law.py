"""A law added from outside src/ (tests/laws/toy_pd_law.py and its config entry) runs
offline, batched (equal to its single runs) and in the lockstep graph, and a law without
a batch step is refused by the batch."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from graphutil import ROOT
from rehab_closed_loop.batch import BatchConfigError, BatchLoop, seed_configs
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.errors import ConfigError
from rehab_config.schema import DEFAULT_CONFIG_FILES, GainSet, load_config

LAWS = ROOT / 'tests' / 'laws'
ENTRY = LAWS / 'toy_pd_law.yaml'
SHORT = {'/**': {'run': {'duration_s': 1.5, 'settle_s': 0.5}}}


@pytest.fixture
def toy_law_path(monkeypatch):
    """The toy law's folder importable here and in every process started from here."""
    monkeypatch.syspath_prepend(str(LAWS))
    monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
        [str(LAWS), *filter(None, [os.environ.get('PYTHONPATH')])]))


def toy_config(**run):
    return load_config([*DEFAULT_CONFIG_FILES, ENTRY],
                       overrides={'/**': {'run': {**SHORT['/**']['run'], **run}}})


def test_the_toy_law_is_registered_by_its_config_entry(toy_law_path):
    cfg = toy_config()
    law = cfg.law
    assert (law.mode, law.label, law.uses_force, law.uses_velocity_estimate) == \
        ('toy_pd', 'PD (toy, tests)', False, False)
    assert_allclose(cfg.gain_set.kp, [400.0, 200.0])
    with pytest.raises(ConfigError, match=r'controller\.gains\.paper\.toy_pd\.kd: expected'):
        load_config([*DEFAULT_CONFIG_FILES, ENTRY], overrides={
            'controller': {'gains': {'paper': {'toy_pd': {'kd': None}}}}})


def test_the_toy_law_runs_offline_and_batched_as_its_single_runs(toy_law_path):
    cfg = toy_config()
    traj, summary = ClosedLoop(cfg).run()
    assert summary['mode'] == 'toy_pd' and summary['stable']
    assert np.isfinite(traj.torque_nm).all() and np.abs(traj.torque_nm).max() > 1.0
    cfgs = seed_configs(cfg, [0, 1])
    trajs, _ = BatchLoop(cfgs).run()
    for b, one in enumerate(cfgs):
        single, _ = ClosedLoop(one).run()
        assert_allclose(trajs[b].position_rad, single.position_rad, rtol=0, atol=1e-12)
        assert_allclose(trajs[b].torque_nm, single.torque_nm, rtol=0, atol=1e-9)


class _NoBatchLaw:
    """A law class with a single-run step only (no ``batched``)."""

    label, style, uses_force, uses_velocity_estimate = 'no batch', (None, '-'), False, False
    Gains = GainSet

    @classmethod
    def from_config(cls, cfg):
        return cls()

    def update(self, *args):
        raise AssertionError('never run: the batch refuses the law first')


def test_the_batch_refuses_a_law_without_a_batch_step(monkeypatch):
    module = type(sys)('no_batch_law')
    module.NoBatchLaw = _NoBatchLaw
    monkeypatch.setitem(sys.modules, 'no_batch_law', module)
    cfg = load_config(overrides={'/**': {'laws': {'no_batch': 'no_batch_law:NoBatchLaw'},
                                         'run': {'mode': 'no_batch'}},
                                 'controller': {'gains': {'paper': {'no_batch': {
                                     'k1': [1.0, 1.0], 'k2': [1.0, 1.0]}}}}})
    with pytest.raises(BatchConfigError, match="law 'no_batch' .* has no batch step"):
        BatchLoop([cfg])


@pytest.mark.graph
def test_the_toy_law_runs_in_the_lockstep_graph_as_offline(toy_law_path, graph_matches_offline):
    summary, _ = graph_matches_offline(['--mode', 'toy_pd', '--config', str(ENTRY),
                                        '--duration', '1.5', '--settle', '0.5', '--seed', '3'])
    assert summary['mode'] == 'toy_pd' and summary['ticks'] == 1500


def test_the_batch_refuses_a_law_whose_runs_differ_in_an_attribute_it_does_not_stack(
        toy_law_path, monkeypatch):
    from toy_pd_law import ToyPDLaw

    class Forgetful(ToyPDLaw):
        per_run = ('kp1', 'kp2', 'kd1')            # kd2 left out

    module = type(sys)('forgetful_law')
    module.Forgetful = Forgetful
    monkeypatch.setitem(sys.modules, 'forgetful_law', module)
    entry = {'/**': {'laws': {'forgetful': 'forgetful_law:Forgetful'},
                     'run': {'mode': 'forgetful', 'duration_s': 0.1, 'settle_s': 0.05}}}
    cfgs = [load_config([*DEFAULT_CONFIG_FILES, ENTRY], overrides={**entry, 'controller': {
        'gains': {'paper': {'forgetful': {'kp': [400.0, 200.0], 'kd': [40.0, kd2]}}}}})
        for kd2 in (10.0, 12.0)]
    with pytest.raises(BatchConfigError, match='Forgetful.kd2 differs between the runs'):
        BatchLoop(cfgs)
    BatchLoop(cfgs[:1])                            # one run: nothing to differ
