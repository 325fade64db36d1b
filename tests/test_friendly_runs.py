"""A new user's runs: the card's command from a fresh shell, short runs, no leftovers.

Tier 1 for the progress rate; the rest start the scripts as processes (tier 3 where
they start the graph, each in its own ROS_DOMAIN_ID, discovery on localhost).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graphutil import (
    ROOT,
    graph_env,
    kill_9,
    processes_mentioning,
    start_bringup_until_running,
    stop,
    wait_no_processes,
)
from rehab_bringup.progress import RateFromFirstTick

BASE_PYTHON = getattr(sys, '_base_executable', None)


def fresh_shell_env(domain_id: int, tmp_path: Path) -> dict[str, str]:
    """What a new terminal has: no venv on PATH, and (worst case) the guard variable of
    another ROS venv's bootstrap hook without its library path."""
    env = graph_env(domain_id)
    venv_bin = str(Path(sys.executable).parent)
    env['PATH'] = os.pathsep.join(p for p in env['PATH'].split(os.pathsep) if p != venv_bin)
    for key in ('VIRTUAL_ENV', 'LD_LIBRARY_PATH', 'PYTHONPATH'):
        env.pop(key, None)
    env['_ROS_WHEELS_BOOTSTRAP_COMPLETE'] = '1'
    env['TMPDIR'] = str(tmp_path)       # where bringup makes its rehab_run_* directory
    return env


def base_python_without_project() -> str:
    if not BASE_PYTHON or sys.prefix == sys.base_prefix:
        pytest.skip('no base interpreter outside the venv')
    probe = subprocess.run([BASE_PYTHON, '-c', 'import rehab_msgs_py'], capture_output=True)
    if probe.returncode == 0:
        pytest.skip(f'{BASE_PYTHON} can import the project itself')
    return BASE_PYTHON


def run_dirs(tmp_path: Path) -> list[Path]:
    return sorted(tmp_path.glob('rehab_run_*'))


def test_rate_counts_from_the_first_tick_not_from_start_up():
    rate = RateFromFirstTick(dt_s=0.001)
    assert rate.update(0, 5.0) is None          # graph still starting
    assert rate.update(400, 9.0) is None        # first tick seen: the origin
    assert rate.update(400, 9.5) is None        # no tick since
    assert rate.update(1400, 10.0) == pytest.approx(1.0)   # 1000 ticks in 1 s
    assert rate.update(2400, 11.0) == pytest.approx(1.0)


def test_card_command_runs_from_a_fresh_shell_without_the_venv(tmp_path, domain_id):
    """`python scripts/bringup.py --mode output_feedback` as the card writes it (shortened)."""
    python = base_python_without_project()
    out = subprocess.run([python, 'scripts/bringup.py', '--mode', 'output_feedback',
                          '--duration', '2', '--quiet', '--domain-id', str(domain_id)],
                         env=fresh_shell_env(domain_id, tmp_path), cwd=ROOT, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'settle_s = duration/4 = 0.5 s' in out.stdout     # short run: settle follows
    assert any(line.split()[:2] == ['settle_s', '0.5'] for line in out.stdout.splitlines())
    assert 'stable' in out.stdout
    assert 'None' not in out.stdout                          # fields without a value: left out
    assert 'no bag kept (--record [DIR]' in out.stdout       # how to keep one
    assert run_dirs(tmp_path) == []                          # a good run leaves nothing


def test_without_a_venv_the_script_says_in_one_line_what_to_run(tmp_path):
    python = base_python_without_project()
    (tmp_path / 'scripts').mkdir()
    for name in ('_venv.py', 'simulate.py'):
        shutil.copy(ROOT / 'scripts' / name, tmp_path / 'scripts' / name)
    out = subprocess.run([python, 'scripts/simulate.py', '--duration', '1'], cwd=tmp_path,
                         env=fresh_shell_env(0, tmp_path), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert 'make setup' in lines[0] and 'source .venv/bin/activate' in lines[0]
    assert 'Traceback' not in out.stderr


@pytest.mark.slow            # three simulate.py processes, one of 21 s
def test_short_duration_settles_at_a_quarter_and_an_explicit_large_settle_is_an_error():
    sim = [sys.executable, str(ROOT / 'scripts' / 'simulate.py'), '--quiet', '--duration', '3']
    ok = subprocess.run([*sim, '--summary-json', '/dev/stdout'], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert '"settle_s": 0.75' in ok.stdout
    assert 'settle_s = duration/4 = 0.75 s' in ok.stdout
    bad = subprocess.run([*sim, '--settle', '5'], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert 'run.settle_s: expected less than run.duration_s (3.0), got 5.0' in bad.stderr
    default = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'simulate.py'),
                              '--quiet', '--duration', '21'], capture_output=True, text=True,
                             timeout=180)
    assert default.returncode == 0 and 'settle_note' not in default.stdout


def test_rejected_parameters_leave_no_run_directory(tmp_path, domain_id):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    safety:\n      torque_limit_nm: [-1.0, 1.0]\n')
    out = subprocess.run([sys.executable, 'scripts/bringup.py', '--config', str(bad),
                          '--duration', '1', '--domain-id', str(domain_id)], cwd=ROOT,
                         env=dict(graph_env(domain_id), TMPDIR=str(tmp_path)), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert 'safety.torque_limit_nm' in out.stderr
    assert run_dirs(tmp_path) == []


def test_a_failed_run_keeps_its_directory_and_names_it(tmp_path, domain_id):
    proc = subprocess.Popen([sys.executable, 'scripts/bringup.py', '--duration', '60',
                             '--quiet', '--domain-id', str(domain_id)], cwd=ROOT,
                            env=dict(graph_env(domain_id), TMPDIR=str(tmp_path)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (
                run_dirs(tmp_path) and (run_dirs(tmp_path)[0] / 'plant.log').exists()
                and 'time starts' in (run_dirs(tmp_path)[0] / 'plant.log').read_text()):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        run_dir = run_dirs(tmp_path)[0]
        kill_9(str(run_dir), 'rehab_controller.node')
        _, err = proc.communicate(timeout=60)
    finally:
        stop(proc)
    assert proc.returncode == 1, err
    assert f'node logs kept in {run_dir}' in err
    assert (run_dir / 'plant.log').exists()
    assert wait_no_processes(str(run_dir)) == []


def test_a_kill_9_of_bringup_leaves_no_node_behind(tmp_path, domain_id):
    """bringup gets no chance to stop its nodes; the kernel sends each one SIGTERM
    (PR_SET_PDEATHSIG), and they shut down as on any SIGTERM."""
    run_dir = tmp_path / 'run'
    proc = start_bringup_until_running(run_dir, domain_id)
    try:
        assert {cmd.split(' -m ')[1].split()[0] for _, cmd in processes_mentioning(
            str(run_dir)) if ' -m ' in cmd} >= {'rehab_robot.node', 'rehab_controller.node'}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        left = wait_no_processes(str(run_dir), timeout=30)
    finally:
        stop(proc, str(run_dir))
    assert left == [], left

