"""Tier 3: the guide's 40-line backend (examples/serial_backend.py) runs the real graph.

``bringup.py --plant serial_backend:SerialArm --clock wall``, as the connect-robot guide
shows it, against a made-up serial arm on a pseudo-terminal (tests/serial_device.py, the
simulated arm behind the device's line protocol).  The robot side does every duty; the
backend only reads and writes every tick, and the arm stays inside its limits.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from graphutil import (
    PYTHON,
    ROOT,
    assert_run_ok,
    graph_env,
    load_json,
    stop,
    wait_no_processes,
)
from rehab_analysis.graph_log import load_tick_log
from rehab_config.schema import load_config
from serial_device import FakeSerialArm

pytestmark = pytest.mark.graph


def test_the_serial_example_backend_runs_the_graph_on_the_wall_clock(tmp_path, domain_id):
    device = FakeSerialArm(load_config())
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    env = {**graph_env(domain_id), 'ARM_PORT': device.port,
           'PYTHONPATH': str(ROOT / 'examples')}
    proc = subprocess.Popen([PYTHON, str(ROOT / 'scripts' / 'bringup.py'), '--plant',
                             'serial_backend:SerialArm', '--clock', 'wall', '--duration', '3',
                             '--quiet', '--domain-id', str(domain_id), '--run-dir',
                             str(run_dir), '--summary-json', str(summary_path)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=180)
    finally:
        stop(proc, str(run_dir))
        device.close()
    assert_run_ok(subprocess.CompletedProcess(proc.args, proc.returncode, out, ''),
                  summary_path)
    plant = load_json(run_dir / 'plant.json')
    assert plant['plant'] == 'serial arm' and plant['completed'], plant
    assert plant['hardware_faults'] == 0
    summary = load_json(summary_path)
    log = dict(load_tick_log(run_dir, 'plant'))
    print(f'exit {proc.returncode}; rms {summary["rms_error_rad"]}; device got '
          f'{len(device.torques)} torques; log rows {int(np.isfinite(log["t_s"]).sum())}')
    assert len(device.torques) >= 2900             # the backend wrote every tick
    # the robot side kept the arm inside the controller's limits all along (a loaded
    # machine may starve the loop: watchdog stops, which assert_run_ok accepts)
    limit = load_config().safety.position_limit_rad
    assert np.all(np.abs(log['position_rad'][np.isfinite(log['t_s'])]) < limit)
    assert wait_no_processes(str(run_dir)) == []

