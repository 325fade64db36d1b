"""bringup's supervisor: a node that ignores SIGINT is asked for its stacks before the
stop escalates, so a hang names its place in the run's output; a node that hangs in
rclpy's teardown after its work is written ends with the code it announced, a counted
warning (tier 1: stand-in node processes, no ROS graph)."""
from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from rehab_bringup.supervisor import NodeSpec, Supervisor


@pytest.mark.slow            # waits out the stop escalation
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


def _stand_in_node(tmp_path, end_run: str, destroy_node: str) -> str:
    """A node process that runs the real shutdown path (process._shutdown, end_process)
    on SIGINT, for a stand-in node with the given end_run and destroy_node bodies."""
    (tmp_path / 'stand_in_node.py').write_text(f'''
import ctypes, faulthandler, signal, threading
from rehab_node_base import process
from rehab_node_base.exit_protocol import STACK_DUMP_SIGNAL
faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)   # as run_nodes does

class StandIn:
    def get_name(self):
        return 'stand_in'
    def end_run(self):
        {end_run}
    def destroy_node(self):
        {destroy_node}

# as run_nodes does: SIGINT ends the wait whatever this process inherited (a shell
# that starts a job in the background hands it SIGINT ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)
print('stand-in up', flush=True)
try:
    threading.Event().wait()
except KeyboardInterrupt:
    pass
process.end_process(process._shutdown([StandIn()], 0))
''')
    return 'stand_in_node'


def _start_and_wait_up(tmp_path, module: str):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    supervisor = Supervisor(env, tmp_path)
    proc = supervisor.start(NodeSpec('stand_in', module, []))
    log = tmp_path / 'stand_in.log'
    deadline = time.monotonic() + 60.0          # until it is up (a loaded machine)
    while 'stand-in up' not in log.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        time.sleep(0.05)
    return supervisor


@pytest.mark.slow            # waits out the stop escalation
def test_a_node_hung_in_teardown_after_its_work_is_written_ends_with_its_own_code(
        tmp_path, capsys):
    """destroy_node blocked in C holding the GIL (as rclpy's destroy_when_not_in_use was
    seen in CI): the node's watchdog exits it with 1, but its log says its work was
    written with code 0, so the supervisor reports 0 and counts the hang."""
    module = _stand_in_node(tmp_path, end_run="open('work.txt', 'w').write('done')",
                            destroy_node='while True: ctypes.PyDLL(None).sleep(60)  # GIL held')
    supervisor = _start_and_wait_up(tmp_path, module)
    codes = supervisor.stop(timeout_s=30.0)
    err = capsys.readouterr().err
    assert codes == {'stand_in': 0}, (codes, err)
    assert supervisor.teardown_hangs == {'stand_in': 1}, err
    assert 'node "stand_in" hung in rclpy teardown after its work was written' in err, err


@pytest.mark.slow            # waits out the stop escalation
def test_the_same_hang_before_the_work_is_written_is_a_failure_named_by_its_stack(
        tmp_path, capsys):
    """end_run itself blocked holding the GIL: no done marker, so the escalation's
    SIGKILL is the node's exit status, and the stacks printed before it name the place.
    (A loop: the stack request's signal ends one libc sleep.)"""
    module = _stand_in_node(tmp_path, destroy_node='pass',
                            end_run='while True: ctypes.PyDLL(None).sleep(60)   # GIL held')
    supervisor = _start_and_wait_up(tmp_path, module)
    codes = supervisor.stop(timeout_s=2.0)
    err = capsys.readouterr().err
    assert codes == {'stand_in': -signal.SIGKILL}, (codes, err)
    assert supervisor.teardown_hangs == {}
    assert 'node "stand_in" ignored SIGINT' in err and 'end_run' in err, err
