"""Tier 3: the wall clock's gentle start, judged by the true arm (the robot side's log).

The paper's start is a step of 0.14 rad on joint 2 into high-gain laws: over 200 N m
from q = 0 with the paper's gains, and 3.8 rad/s and 21 N m with the wall-clock
profile.  A real arm with a patient attached must not start like that: on the wall
clock the first law step re-enters from the measured arm (rehab_controller.reentry),
so the arm moves within the torque limit to the reference before tracking begins.
Separate processes and the composed one alike: the first second stays below 1 rad/s
and 15 N m, and the summary reports the move.
"""
from __future__ import annotations

import numpy as np
import pytest

from graphutil import assert_run_ok, load_json, run_script, wait_no_processes
from rehab_analysis.graph_log import load_tick_log

pytestmark = pytest.mark.graph


@pytest.mark.parametrize('composed', [False, True], ids=['separate', 'composed'])
def test_the_first_second_on_the_wall_clock_is_gentle(tmp_path, domain_id, composed):
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    result = run_script('bringup.py', ['--clock', 'wall', '--duration', '3', '--quiet',
                                       '--domain-id', str(domain_id), '--run-dir',
                                       str(run_dir), '--summary-json', str(summary_path)]
                        + (['--composed'] if composed else []), domain_id, timeout=180)
    assert_run_ok(result, summary_path)
    summary = load_json(summary_path)
    log = dict(load_tick_log(run_dir, 'plant'))
    first = np.isfinite(log['t_s']) & (log['t_s'] < 1.0)
    speed = float(np.max(np.abs(log['velocity_radps'][first])))
    torque = float(np.nanmax(np.abs(log['applied_torque_nm'][first])))
    move = summary['start_move']
    print(f'first second: max |v| {speed:.3f} rad/s, max |tau| {torque:.2f} N m; '
          f'start_move {move}')
    assert speed < 1.0 and torque < 15.0
    assert move['offset_rad'][1] == pytest.approx(-0.14, abs=0.02)   # q2 went to q_d(0)
    assert max(move['peak_torque_nm']) < 15.0
    assert wait_no_processes(str(run_dir)) == []
