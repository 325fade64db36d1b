"""scripts/reproduce_paper.py: nine runs, one report with figures, claims and assumptions."""
from __future__ import annotations

import json
import subprocess
import time
from html import escape

import numpy as np
import pytest

from graphutil import processes_mentioning, run_script


def run(args: list, domain_id: int = 0, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return run_script('reproduce_paper.py', args, domain_id, timeout)


@pytest.mark.slow
def test_offline_engine_writes_the_full_report(tmp_path):
    out = tmp_path / 'paper'
    result = run(['--engine', 'offline', '--duration', '2', '--out', out])
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    # the paper's nine, then the baselines' nine (pid, computed_torque, slotine_li)
    assert any(line.startswith('[1/18] model_based / circle ... done in') for line in lines)
    assert any(line.startswith('[5/18] state_feedback / mass_change ... done in')
               for line in lines)
    assert any(line.startswith('[9/18] output_feedback / step ... done in') for line in lines)
    assert any(line.startswith('[18/18] slotine_li / step ... done in') for line in lines)

    figures = sorted((out / 'figures').glob('*.png'))
    assert len(figures) == 12                       # 4 kinds x 3 scenarios, laws overlaid
    assert all(f.stat().st_size > 10_000 for f in figures)
    html = (out / 'report.html').read_text()
    assert html.count('src="data:image/png;base64,') == len(figures)
    for text in ('Figs. 3-4', 'Fig. 6', 'Figs. 8-9', 'Fig. 12', 'Figs. 13-14', 'Fig. 15'):
        assert text in html, text
    # the claims, each with a verdict
    claims = json.loads((out / 'claims.json').read_text())
    assert len(claims) == 7
    verdict = {True: 'met', False: 'not met', None: 'not evaluated'}
    for c in claims:
        flags = [row[2] for row in c['rows'] if row[2] is not None]
        assert c['met'] == (all(flags) if flags else None), c     # its rows decide it
        # and the report's summary table shows that verdict next to the claim
        cells = (c['claim'], c['source'], verdict[c['met']])
        assert ''.join(f'<td>{escape(cell)}</td>' for cell in cells) in html, cells
        # with the NN laws against the best baseline, where the claim has a quantity
        against = c['against_baselines']
        if 'weight' in c['claim'] or 'observer' in c['claim']:
            assert against['best_baseline'] is None, against
        elif against['best_baseline'] is not None:
            assert against['best_baseline'] in ('pid', 'computed_torque', 'slotine_li')
            assert set(against['nn']) == {'state_feedback', 'output_feedback'}, against
    mass = next(c for c in claims if 'mass change' in c['claim'])
    assert mass['met'] is None                      # a 2 s run never reaches t = 20 s
    torque = next(c for c in claims if 'N m' in c['claim'])
    assert len(torque['rows']) == 3 and '-5..14' in torque['claim']
    # the assumptions the paper leaves open
    for text in ('l_ci', '9.81', 'l_c1', 'one draw per 1 ms tick', 'corners', 'zoh_newest',
                 'clipped at [50, 50] N m', 'model_based_knows_mass_change', 'recomputed',
                 'explicit Euler', 'Stability criterion'):
        assert text in html, text
    results = json.loads((out / 'results.json').read_text())
    assert len(results) == 18
    assert {(r['scenario'], r['mode']) for r in results} == {
        (s, m) for s in ('circle', 'mass_change', 'step')
        for m in ('model_based', 'state_feedback', 'output_feedback', 'pid',
                  'computed_torque', 'slotine_li')}
    assert all(r['summary']['ticks'] == 2000 for r in results)


@pytest.mark.graph
def test_graph_engine_records_each_run_and_matches_the_bag(tmp_path, domain_id):
    out = tmp_path / 'paper'
    result = run(['--engine', 'graph', '--duration', '1.5', '--scenarios', 'circle',
                  '--modes', 'state_feedback', '--baselines', '', '--domain-id', domain_id,
                  '--out', out], domain_id)
    assert result.returncode == 0, result.stdout + result.stderr
    assert '[1/1] state_feedback / circle ... done in' in result.stdout
    (entry,) = json.loads((out / 'results.json').read_text())
    assert entry['bag_equals_live'] is True
    assert entry['dropped'] == 0
    bag = out / 'bags' / 'circle_state_feedback'
    assert (bag / 'metadata.yaml').exists()
    assert entry['summary']['clock'] == 'sim' and entry['summary']['ticks'] == 1500
    assert (out / 'report.html').exists()
    deadline = time.monotonic() + 10
    while processes_mentioning(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_mentioning(str(out)) == []


def _traj(torque: float, error: float, n: int = 3000):
    from rehab_analysis.summary import Trajectory
    t = np.arange(n) * 1e-3
    traj = Trajectory.empty(n)
    traj.t_s[:] = t
    traj.reference_rad[:] = 0.1
    traj.position_rad[:] = 0.1 + error
    traj.velocity_radps[:] = 0.0
    traj.reference_velocity_radps[:] = 0.0
    traj.torque_nm[:] = torque
    traj.saturated[:] = False
    traj.weight_norm[:] = 0.01
    traj.nn_torque_nm[:] = 0.0
    traj.z2_radps[:] = 0.0
    traj.force_n[:] = 0.0
    return traj


def test_claims_follow_the_numbers():
    from rehab_analysis.report import evaluate_claims
    from rehab_analysis.summary import compute_summary
    from rehab_config.schema import RunParams

    def result(torque, error, mode='state_feedback'):
        traj = _traj(torque, error)
        run = RunParams(mode=mode, scenario='circle', gains='paper', network='paper',
                        wall_clock_gains='deployment', wall_clock_network='learning',
                        duration_s=3.0, settle_s=1.0, latency_ms=0.0,
                        stability_error_bound_rad=0.05)
        summary = compute_summary(traj, run, clock='offline', wall_time_s=1.0,
                                  uses_observer=False)
        return {'traj': traj, 'summary': summary}

    good = evaluate_claims({('circle', 'state_feedback'): result(5.0, 1e-3),
                            ('step', 'state_feedback'): result(5.0, 1e-3)}, 1.0, 0.05)
    by_claim = {c['claim']: c['met'] for c in good}
    assert all(v in (True, None) for v in by_claim.values()), by_claim
    bad = evaluate_claims({('circle', 'state_feedback'): result(20.0, 0.02),
                           ('step', 'state_feedback'): result(5.0, 0.2)}, 1.0, 0.05)
    by_claim = {c['claim']: c['met'] for c in bad}
    assert by_claim['The tracking error converges to a small neighbourhood of zero'] is False
    assert next(v for k, v in by_claim.items() if 'N m' in k) is False
    assert next(v for k, v in by_claim.items() if 'step' in k) is False
    assert next(v for k, v in by_claim.items() if 'bounded' in k and 'closed' in k) is False


@pytest.mark.slow
def test_offline_seed_study_puts_both_profiles_side_by_side(tmp_path):
    out = tmp_path / 'seeds'
    result = run(['--engine', 'offline', '--duration', '2', '--seeds', '2', '--scenarios',
                  'circle', '--networks', 'paper,learning', '--out', out])
    assert result.returncode == 0, result.stdout + result.stderr
    assert '[6/6] output_feedback / circle / learning network x 2 seeds ... done' \
        in result.stdout
    html = (out / 'report.html').read_text()
    assert 'Seed study: 2 seeds, profiles paper, learning' in html
    assert 'paper (the paper&#x27;s network' in html
    assert 'learning (ours, not in the paper)' in html
    assert 'met in 2 of 2 seeds' in html or 'met in 1 of 2 seeds' in html
    assert '&plusmn;' in html
    for kind in ('envelope', 'weights'):
        assert (out / 'figures' / f'seeds_circle_{kind}.png').stat().st_size > 10_000
    study = json.loads((out / 'seed_study.json').read_text())
    assert study['seeds'] == [0, 1] and study['networks'] == ['paper', 'learning']
    assert len(study['runs']) == 6
    learning_of = next(r for r in study['runs']
                       if r['network'] == 'learning' and r['mode'] == 'output_feedback')
    assert [s['network'] for s in learning_of['summaries']] == ['learning', 'learning']
    # the main part of the report is the paper profile's first seed, as without --seeds
    results = json.loads((out / 'results.json').read_text())
    assert {r['summary']['network'] for r in results} == {'paper'}


def test_the_nn_laws_are_held_against_the_best_baseline_claim_by_claim():
    """Hand-made runs: the NN's final-window error 1 mrad, the baselines' 2 mrad (pid)
    and 5 mrad (slotine_li): on the circle's convergence claim the NN is better than the
    best baseline (pid, 2 mrad); at 2.1 mrad it is equal (within 10 %), at 3 worse; an
    unstable NN is worse than any stable baseline."""
    from rehab_analysis.report import compare_with_baselines

    def runs(errors: dict, stable=True) -> dict:
        return {('circle', mode): {'traj': _traj(5.0, e), 'summary': {
            'stable': stable, 'max_abs_error_rad': [e, e], 'torque_min_nm': [5.0, 5.0],
            'torque_max_nm': [5.0, 5.0]}} for mode, e in errors.items()}
    baselines = runs({'pid': 2e-3, 'slotine_li': 5e-3})

    def converges(nn_error: float, stable=True) -> dict:
        out = compare_with_baselines(
            runs({'state_feedback': nn_error, 'output_feedback': nn_error}, stable),
            baselines, settle_s=0.5)
        return next(c for c in out if 'small neighbourhood' in c['claim'])
    entry = converges(1e-3)
    assert entry['best_baseline'] == 'pid' and entry['baseline_value'] == pytest.approx(2.0)
    assert entry['unit'] == 'mrad'
    assert entry['nn']['output_feedback'] == {'value': pytest.approx(1.0), 'verdict': 'better'}
    assert converges(2.1e-3)['nn']['state_feedback']['verdict'] == 'equal'
    assert converges(3e-3)['nn']['state_feedback']['verdict'] == 'worse'
    assert converges(1e-3, stable=False)['nn']['state_feedback']['verdict'] == 'worse'
    # the torque claim: all inside -5..14 N m, nothing outside: equal at 0
    out = compare_with_baselines(runs({'output_feedback': 1e-3}), baselines, settle_s=0.5)
    torque = next(c for c in out if 'N m' in c['claim'])
    assert torque['nn']['output_feedback']['verdict'] == 'equal'
    # the claims about the network alone have no baseline column
    assert all(c['best_baseline'] is None for c in out
               if 'weight' in c['claim'] or 'observer' in c['claim'])
