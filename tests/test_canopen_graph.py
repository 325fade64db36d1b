"""Tier 3: ``bringup.py --plant canopen --emulate`` runs the paper's circle in lockstep,
and on the wall clock at the rate the bus holds (config/canopen_wall.yaml).

The robot side over the CANopen backend, two emulated CiA 402 drives whose motors are
the simulated arm (torque in per mille of the rated torque, position in encoder
counts): exit 0, verdict ok, and the rms error within 10 % of the simulated plant's on
the same seed (offline, equal to the lockstep graph on the simulated plant: tests/
test_graph.py); what differs is the quantisation.
"""
from __future__ import annotations

import pytest

from graphutil import ROOT, load_json, run_script, wait_no_processes, wall_clock_until_stable

pytestmark = pytest.mark.graph

ARGS = ['--mode', 'output_feedback', '--duration', '2', '--settle', '0.5', '--seed', '4']


def test_the_circle_on_emulated_canopen_drives_matches_the_simulated_plant(tmp_path,
                                                                           domain_id):
    offline = run_script('simulate.py', [*ARGS, '--quiet', '--summary-json',
                                         str(tmp_path / 'sim.json')], domain_id)
    assert offline.returncode == 0, offline.stderr
    run_dir = tmp_path / 'run'
    graph = run_script('bringup.py', [*ARGS, '--plant', 'canopen', '--emulate', '--quiet',
                                      '--domain-id', str(domain_id), '--run-dir',
                                      str(run_dir), '--summary-json',
                                      str(tmp_path / 'canopen.json')], domain_id, timeout=600)
    assert graph.returncode == 0, graph.stdout + graph.stderr
    sim, canopen = load_json(tmp_path / 'sim.json'), load_json(tmp_path / 'canopen.json')
    assert canopen['safety']['verdict'] == 'ok'
    assert load_json(run_dir / 'plant.json')['plant'] == 'canopen'
    print(f'rms sim {sim["rms_error_rad"]}, canopen {canopen["rms_error_rad"]}')
    for joint in range(2):
        assert canopen['rms_error_rad'][joint] == pytest.approx(sim['rms_error_rad'][joint],
                                                                rel=0.10)
    assert wait_no_processes(str(run_dir)) == []


def test_the_wall_clock_circle_on_emulated_drives_at_the_bus_rate_is_stable(tmp_path,
                                                                           domain_id):
    """config/canopen_wall.yaml (250 Hz, what the bus held in the benchmark): the output-
    feedback circle with the deployment gains is stable with no safety stop.  As in
    tests/test_graph.py, a run that is not stable and did not keep time (more than 1 %
    of the ticks late or without a command: a stall of the loaded machine) is made once
    more; timing is bench/benchmark_canopen.py's to measure."""
    summary, attempts = wall_clock_until_stable(tmp_path, domain_id, [
        '--plant', 'canopen', '--emulate', '--config',
        ROOT / 'config' / 'canopen_wall.yaml', '--mode', 'output_feedback',
        '--duration', '8', '--settle', '2'], timeout=600)
    assert summary['clock'] == 'wall' and summary['gains'] == 'deployment'
    assert attempts[-1]['stable'] and attempts[-1]['stops'] == [], attempts
    assert summary['ticks'] == 8 * 250          # the loop ran at the file's rate
