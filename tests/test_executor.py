"""Guard: the nodes drive rclpy's EventsExecutor with spin_once(timeout_sec=...).

In rclpy 7.1.6 ``EventsExecutor.spin()`` busy-loops at 100 % of a core while idle.
Tier 1 checks the code; tier 3 runs one idle node process and reads its CPU time.
"""
from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graphutil import RosTester, start_node, stop

SRC = Path(__file__).resolve().parents[1] / 'src'


def _calls(path: Path) -> list[ast.Call]:
    return [n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Call)]


def test_no_node_code_calls_spin_and_the_node_loop_spins_once_with_a_timeout():
    for path in SRC.glob('rehab_*/*.py'):
        for call in _calls(path):
            func = call.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            assert name != 'spin', f'{path}:{call.lineno}: spin() busy-loops; use spin_once'
    loop = [c for c in _calls(SRC / 'rehab_node_base' / 'process.py')
            if isinstance(c.func, ast.Attribute) and c.func.attr == 'spin_once']
    assert loop and all(any(k.arg == 'timeout_sec' for k in c.keywords) for c in loop)


def _cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@pytest.mark.graph
def test_an_idle_node_process_does_not_busy_loop(tmp_path, domain_id):
    """An observer with no /joint_states publisher only waits: a busy-looping executor
    would burn about a second of CPU per second (at least a share of a core even on a
    loaded machine); waiting costs a few per cent at most."""
    from diagnostic_msgs.msg import DiagnosticArray
    tester = RosTester(domain_id)
    proc = start_node('rehab_observer.node', domain_id, {'runtime.log_dir': str(tmp_path)})
    try:
        diagnostics = tester.collect(DiagnosticArray, '/diagnostics', 10)
        # two 1 Hz diagnostics: start-up (imports, discovery) is over, the loop spins
        assert tester.spin_until(lambda: len(diagnostics) >= 2, timeout=60), 'no diagnostics'
        assert proc.poll() is None
        cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
        tester.spin_for(4.0)          # the measurement window
        share = (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - t0)
    finally:
        stop(proc)
        tester.close()
    print(f'idle observer: {100 * share:.1f} % of a core')
    assert share < 0.15


def _shut_down_a_stand_in(tmp_path: Path, destroy_node: str) -> subprocess.CompletedProcess:
    """process._shutdown and end_process, as after a run, in a process of their own, for
    a stand-in node whose end_run writes its 'log' and whose destroy_node runs the
    given line."""
    script = tmp_path / 'stand_in.py'
    script.write_text(f'''
import ctypes, sys, threading
from rehab_node_base import process

class StandIn:
    def get_name(self):
        return 'stand_in'
    def end_run(self):
        open({str(tmp_path / 'log.txt')!r}, 'w').write('written')
    def destroy_node(self):
        {destroy_node}

process.end_process(process._shutdown([StandIn()], 0))
''')
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow            # waits out the teardown grace
def test_a_hung_rclpy_teardown_still_ends_the_process_after_the_logs(tmp_path):
    """_shutdown writes every node's log, then gives rclpy's teardown SHUTDOWN_GRACE_S;
    a teardown that hangs (seen once in CI: the reference node until bringup's SIGKILL)
    ends the process with its exit code instead."""
    done = _shut_down_a_stand_in(tmp_path, 'threading.Event().wait()   # never returns')
    assert done.returncode == 0, done.stderr
    assert 'rclpy shutdown hung' in done.stderr
    assert (tmp_path / 'log.txt').read_text() == 'written'


@pytest.mark.slow            # waits out the teardown grace
def test_a_teardown_hung_while_holding_the_gil_still_ends_with_every_stack(tmp_path):
    """The Python timer cannot run while a C call holds the GIL; faulthandler's C
    watchdog then dumps every thread's stack and exits 1.  The stand-in's destroy_node
    sleeps in libc through ctypes.PyDLL, which keeps the GIL."""
    done = _shut_down_a_stand_in(tmp_path, 'ctypes.PyDLL(None).sleep(60)   # GIL held')
    assert done.returncode == 1, done.stderr
    assert 'Timeout' in done.stderr and 'destroy_node' in done.stderr, done.stderr
    assert (tmp_path / 'log.txt').read_text() == 'written'
    # ...and before the hang it said its work was written, with its own exit code,
    # which bringup takes instead of the watchdog's 1 (exit_protocol)
    from rehab_node_base.exit_protocol import read_done_code
    assert read_done_code(done.stderr) == 0, done.stderr


def test_a_failing_rclpy_teardown_is_a_warning_once_the_logs_are_written(tmp_path):
    """destroy_node raising (rclpy's RCLError, say) after end_run wrote the log:
    the teardown goes on, a warning names the error, the exit code stays."""
    done = _shut_down_a_stand_in(tmp_path, "raise RuntimeError('rcl node is invalid')")
    assert done.returncode == 0, done.stderr
    assert 'rclpy teardown failed: RuntimeError: rcl node is invalid' in done.stderr
    assert (tmp_path / 'log.txt').read_text() == 'written'


@pytest.mark.graph
def test_a_stopped_node_leaves_without_the_interpreters_finalization(tmp_path, domain_id):
    """After its logs and rclpy's teardown a node ends with os._exit: finalization
    (garbage collection of handles in no fixed order, C++ static destructors) is where
    nodes hung in CI until bringup's SIGKILL.  A real observer process, with an atexit
    handler that would never return: it still exits 0 on SIGINT, its log written."""
    from diagnostic_msgs.msg import DiagnosticArray

    from graphutil import ROOT, graph_env
    script = tmp_path / 'observer_with_hanging_exit.py'
    script.write_text('''
import atexit, sys, threading
atexit.register(lambda: threading.Event().wait())     # finalization would hang here
from rehab_observer import node
node.main(sys.argv)
''')
    cmd = [sys.executable, str(script), '--ros-args',
           '--params-file', str(ROOT / 'config' / 'rehab.yaml'),
           '-p', f'runtime.log_dir:={tmp_path}']
    proc = subprocess.Popen(cmd, env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    tester = RosTester(domain_id)
    try:
        diagnostics = tester.collect(DiagnosticArray, '/diagnostics', 10)
        assert tester.spin_until(lambda: len(diagnostics) >= 1, timeout=60), 'no diagnostics'
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        stop(proc)
        tester.close()
    assert proc.returncode == 0, out
    assert list(tmp_path.glob('observer*.json')), (out, list(tmp_path.iterdir()))
