"""bringup's supervisor: a node that ignores SIGINT is asked for its stacks before the
stop escalates, so a hang names its place in the run's output (tier 1: a stand-in
node process, no ROS)."""
from __future__ import annotations

import os
import signal
import sys
import time

from rehab_bringup.supervisor import NodeSpec, Supervisor


def test_a_node_that_ignores_sigint_has_its_stacks_printed_then_is_stopped(tmp_path, capsys):
    (tmp_path / 'deaf_node.py').write_text('''
import faulthandler, signal, sys, time
from rehab_node_base.process import STACK_DUMP_SIGNAL
faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)   # as run_nodes does
signal.signal(signal.SIGINT, signal.SIG_IGN)                 # a stop that never happens

def stuck_in_teardown():
    while True:
        time.sleep(0.05)

print('deaf node up', flush=True)
stuck_in_teardown()
''')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    supervisor = Supervisor(env, tmp_path)
    proc = supervisor.start(NodeSpec('deaf', 'deaf_node', []))
    log = tmp_path / 'deaf.log'
    deadline = time.monotonic() + 60.0          # until it is up (a loaded machine)
    while 'deaf node up' not in log.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        time.sleep(0.05)
    codes = supervisor.stop(timeout_s=1.0)
    err = capsys.readouterr().err
    assert codes == {'deaf': -signal.SIGTERM}, (codes, err)
    assert 'node "deaf" ignored SIGINT' in err, err
    assert 'stuck_in_teardown' in err and 'deaf_node.py' in err, err
    assert 'did not stop; sending SIGTERM' in err
