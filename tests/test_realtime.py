"""Tier 1: the real-time settings are validated, and a refusal is a warning (no ROS)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from rehab_config.errors import ConfigError
from rehab_node_base.realtime import RealtimeOptions, apply_realtime, parse_realtime


def test_defaults_are_off():
    assert parse_realtime({}) == RealtimeOptions(0, (), False)
    assert not parse_realtime({}).any


def test_valid_values_parse():
    assert parse_realtime({'rt_priority': 80, 'rt_cpus': '0, 1', 'rt_lock_memory': 'true'}) \
        == RealtimeOptions(80, (0, 1), True)


@pytest.mark.parametrize('runtime, key', [
    ({'rt_priority': 100}, 'runtime.rt_priority'),
    ({'rt_priority': -1}, 'runtime.rt_priority'),
    ({'rt_priority': 'high'}, 'runtime.rt_priority'),
    ({'rt_priority': True}, 'runtime.rt_priority'),
    ({'rt_cpus': 'one'}, 'runtime.rt_cpus'),
    ({'rt_cpus': '-1'}, 'runtime.rt_cpus'),
    ({'rt_lock_memory': 'yes'}, 'runtime.rt_lock_memory'),
])
def test_bad_values_are_named_errors(runtime, key):
    with pytest.raises(ConfigError, match=key.replace('.', r'\.')):
        parse_realtime(runtime)


def test_an_os_refusal_warns_once_per_key_naming_it_and_carries_on():
    # A child process that has dropped the right to raise its priority (RLIMIT_RTPRIO 0,
    # not root-exempt only if CAP_SYS_NICE is absent), so run as nobody where possible.
    code = (
        'import os, resource\n'
        'from rehab_node_base.realtime import RealtimeOptions, apply_realtime\n'
        'resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n'
        'resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))\n'
        'if os.getuid() == 0:\n'
        '    os.setgid(65534); os.setuid(65534)\n'
        'warnings = []\n'
        'done = apply_realtime(RealtimeOptions(50, (), True), warnings.append)\n'
        'print(done); print(len(warnings)); print(warnings)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "{'rt_priority': False, 'rt_lock_memory': False}", out.stdout
    assert lines[1] == '2'
    assert 'runtime.rt_priority' in lines[2] and 'runtime.rt_lock_memory' in lines[2]


def test_affinity_is_applied_to_this_process(tmp_path):
    cpus = sorted(os.sched_getaffinity(0))
    warnings = []
    before = os.sched_getaffinity(0)
    try:
        done = apply_realtime(RealtimeOptions(0, (cpus[0],), False), warnings.append)
        assert done == {'rt_cpus': True} and warnings == []
        assert os.sched_getaffinity(0) == {cpus[0]}
    finally:
        for tid in os.listdir('/proc/self/task'):
            os.sched_setaffinity(int(tid), before)
