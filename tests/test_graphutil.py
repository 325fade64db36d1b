"""Tier 1: the test helpers themselves (domains, stopping processes, comparing summaries)."""
from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graphutil import (
    DOMAIN_BLOCK,
    PYTHON,
    ROOT,
    new_domain_id,
    processes_mentioning,
    stop,
    wait_no_processes,
    wait_until_connected,
)
from rehab_analysis.summary import SUMMARY_REL, summary_differences


def test_domain_ids_come_from_one_block_round_robin():
    ids = [new_domain_id() for _ in range(DOMAIN_BLOCK + 1)]
    assert len(set(ids[:DOMAIN_BLOCK])) == DOMAIN_BLOCK
    assert ids[DOMAIN_BLOCK] in ids[:DOMAIN_BLOCK]
    assert max(ids) - min(ids) == DOMAIN_BLOCK - 1
    assert 1 <= min(ids) and max(ids) <= 101


def test_domain_base_from_the_environment():
    code = ('import sys; sys.path.insert(0, "tests"); import graphutil; '
            'print([graphutil.new_domain_id() for _ in range(3)])')
    out = subprocess.run([PYTHON, '-c', code], cwd=ROOT, capture_output=True, text=True,
                         env={'REHAB_TEST_DOMAIN_BASE': '40', 'PATH': '/usr/bin:/bin'},
                         check=True).stdout
    assert out.strip() == '[40, 41, 42]'


def literal_domain_ids(source: str) -> list[str]:
    """Places in a test's source that give a ROS domain as a number literal."""
    patterns = (r"DOMAIN\w*\s*=\s*\d+", r"domain_id\s*=\s*\d+", r"'--domain-id',\s*'?\d+",
                r"(?:RosTester|tester)\(\s*\d+",
                r"(?:start_node|start_script|run_script)\([^)]*?,\s*\d+\b",
                r"ROS_DOMAIN_ID'\]?\s*[:=]\s*'\d+")
    return [m.group(0) for p in patterns for m in re.finditer(p, source)]


def test_literal_domain_ids_are_found():
    for bad in ("DOMAIN = 150", "run_split(h, p, domain_id=152)", "RosTester(153, name='x')",
                "start_node('rehab_controller.node', 153, {})", "['--domain-id', '7']",
                "env['ROS_DOMAIN_ID'] = '5'"):
        assert literal_domain_ids(bad), bad
    assert literal_domain_ids("start_node('m', domain_id, {'a': 1})") == []


def test_every_test_takes_its_domain_from_the_one_helper():
    """A fixed domain can collide with another suite or an engineer's run (CI saw a
    benchmark's node on the domain a test had hard-coded)."""
    found = {p.name: literal_domain_ids(p.read_text())
             for p in sorted((ROOT / 'tests').glob('test_*.py')) if p.name != Path(__file__).name}
    assert {name: hits for name, hits in found.items() if hits} == {}


def test_stop_leaves_nothing_that_names_the_run(tmp_path):
    """A parent that started a child in a session of its own (as bringup starts its
    nodes), then ignores SIGTERM: stop() kills both."""
    marker = str(tmp_path / 'run-marker')
    child = (f'import subprocess, time; subprocess.Popen([{sys.executable!r}, "-c", '
             f'"import time; time.sleep(600)", {marker!r}], start_new_session=True); '
             f'print("started", flush=True); time.sleep(600)')
    parent = subprocess.Popen([sys.executable, '-c', 'import signal; '
                               'signal.signal(signal.SIGTERM, signal.SIG_IGN); ' + child,
                               marker], stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        assert parent.stdout.readline().strip() == 'started'
        deadline = time.monotonic() + 10.0         # until both have their command lines
        while len(processes_mentioning(marker)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(processes_mentioning(marker)) == 2
    finally:
        stop(parent, marker, timeout=1.0)
    assert parent.returncode == -9
    assert wait_no_processes(marker, 5.0) == []


def test_summary_differences_hand_examples():
    a = {'mode': 'x', 'rms': [1.0, 2.0], 'stable': True, 'nan': math.nan,
         'timing': {'p50': 1.0}, 'wall_time_s': 3.0}
    close = 1.0 + 0.5 * SUMMARY_REL
    assert summary_differences(a, {**a, 'rms': [close, 2.0]}) == []
    assert summary_differences(a, {**a, 'rms': [1.0 + 3 * SUMMARY_REL, 2.0]}) == [
        f'rms: [1.0, 2.0] != [{1.0 + 3 * SUMMARY_REL!r}, 2.0]']
    assert summary_differences(a, {**a, 'stable': False}) == ['stable: True != False']
    assert summary_differences(a, {**a, 'wall_time_s': 9.0}, skip=('wall_time_s',)) == []
    assert summary_differences(a, {**a, 'timing': {'p50': 2.0}}) == ['timing.p50: 1.0 != 2.0']
    assert summary_differences(a, {k: v for k, v in a.items() if k != 'mode'}) == [
        'mode: missing']
    assert summary_differences(a, {**a, 'rms': [1.0]}) == ['rms: [1.0, 2.0] != [1.0]']


@pytest.mark.parametrize('value', [0.0, -1e-300])
def test_summary_differences_near_zero(value):
    assert summary_differences({'x': value}, {'x': value}) == []
    assert summary_differences({'x': 0.0}, {'x': 1e-12}) == ['x: 0.0 != 1e-12']


def _printer(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def test_wait_until_connected_returns_on_the_log_line_and_stop_keeps_all_output():
    proc = _printer("import sys, time\nprint('[INFO] [1.0] [observer]: starting')\n"
                    "print('[INFO] [1.1] [observer]: connected', flush=True)\n"
                    "time.sleep(0.3); print('after')")
    wait_until_connected(proc, timeout=20.0)
    proc.wait(timeout=20.0)                   # it prints the rest and exits by itself
    out = stop(proc, timeout=10.0)
    assert out.index('starting') < out.index('connected') < out.index('after')


def test_wait_until_connected_fails_with_the_output_of_a_node_that_never_connects():
    proc = _printer("import time\nprint('[INFO] [1.0] [observer]: waiting', flush=True)\n"
                    "time.sleep(30)")
    try:
        with pytest.raises(AssertionError, match='(?s)did not log "connected".*waiting'):
            wait_until_connected(proc, timeout=1.0)
    finally:
        stop(proc, timeout=5.0)
