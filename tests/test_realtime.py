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
    assert parse_realtime({'rt_priority': 40, 'rt_receive_priority': 75}) \
        == RealtimeOptions(40, (), False, 75)


@pytest.mark.parametrize('runtime, key', [
    ({'rt_priority': 100}, 'runtime.rt_priority'),
    ({'rt_priority': -1}, 'runtime.rt_priority'),
    ({'rt_priority': 'high'}, 'runtime.rt_priority'),
    ({'rt_priority': True}, 'runtime.rt_priority'),
    ({'rt_receive_priority': 100}, 'runtime.rt_receive_priority'),
    ({'rt_receive_priority': 'high'}, 'runtime.rt_receive_priority'),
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


def test_the_receive_priority_goes_to_the_dds_threads_only():
    """The recorder's case: its loop at 40, Fast DDS's threads (named dds.*) at 75."""
    code = (
        'import os, threading, time, rclpy\n'
        'from rehab_node_base.realtime import RealtimeOptions, apply_realtime\n'
        'rclpy.init(); node = rclpy.create_node("rt_check")\n'
        'done = apply_realtime(RealtimeOptions(40, (), False, 75), print)\n'
        'for tid in os.listdir("/proc/self/task"):\n'
        '    name = open(f"/proc/self/task/{tid}/comm").read().strip()\n'
        '    print(name.startswith("dds."), os.sched_getparam(int(tid)).sched_priority)\n'
        'print(done)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='OFF'))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    if "'rt_priority': False" in lines[-1]:
        pytest.skip(f'SCHED_FIFO refused here: {lines[-1]}')
    assert lines[-1] == "{'rt_priority': True, 'rt_receive_priority': True}", out.stdout
    threads = [line.split() for line in lines[:-1] if line.split()[0] in ('True', 'False')]
    assert {p for dds, p in threads if dds == 'True'} == {'75'}, out.stdout
    assert {p for dds, p in threads if dds == 'False'} == {'40'}, out.stdout
