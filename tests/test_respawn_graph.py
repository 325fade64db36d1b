"""Tier 3: a node that dies comes back (rehab_bringup.respawn), the arm held meanwhile.

A 20 s wall-clock run (30 s when the console resumes: each console call is a new
process that must discover the graph); 5 s into it (the plant's tick on /diagnostics says so) the
controller, or the observer, is killed with SIGKILL.  bringup holds the arm on the
robot side, restarts the node once the dead one left the graph, drives it through
configure and activate, and resumes: by itself with ``safety.outage.auto_resume``
(simulation and tests), or when the operator runs ``scripts/estop.py resume``.  Each
run must finish with the outage named in the summary; the TRUE arm (the plant's own
tick log) moves at most 0.05 rad from where the stop began until the resume; and the
tracking error after the resume (from 1 s on, past the re-entry's 0.5 s blend) is
within twice its median before the kill (from 2 s on, past the gentle start).
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from graphutil import (
    RosTester,
    diagnostics_of,
    kill_9,
    load_json,
    realtime_flag,
    run_script,
    start_script,
    stop,
)
from rehab_analysis.graph_log import load_tick_log
from rehab_config.schema import load_config
from rehab_controller.reference import Reference

pytestmark = pytest.mark.graph

KILL_AT_TICK, MAX_MOVE_RAD = 5000, 0.05
MODULES = {'controller': 'rehab_controller.node', 'observer': 'rehab_observer.node'}


class Output:
    """bringup's merged output, read by a thread as it comes."""

    def __init__(self, proc):
        self.proc, self.lines, self.event = proc, [], threading.Event()
        self.wanted = ''
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if self.wanted and self.wanted in line:
                self.event.set()

    def wait_for(self, text: str, timeout: float) -> None:
        """Until bringup says ``text``; fails at once when it ended without."""
        self.wanted = text
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            ended = self.proc.poll() is not None and not self.thread.is_alive()
            assert not ended and time.monotonic() < deadline, \
                f'no "{text}" in {timeout:g} s:\n{self.text}'
            self.event.wait(0.2)

    @property
    def text(self) -> str:
        return ''.join(self.lines)


def run_with_a_kill(tmp_path, domain_id, victim: str, auto_resume: bool, duration_s: float):
    """The run, the kill at tick 5000 and (without auto_resume) the console's resume;
    returns (bringup's exit code, its output, the summary, the plant's tick log)."""
    run_dir, summary_path = tmp_path / 'run', tmp_path / 'summary.json'
    config = tmp_path / 'outage.yaml'
    config.write_text('/**:\n  ros__parameters:\n    safety:\n      outage:\n'
                      f'        auto_resume: {str(auto_resume).lower()}\n')
    # the wall clock's real-time settings where the OS permits them, as a robot's loop
    # runs (and test_graph's wall-clock test): at the normal priority next to two CPU
    # hogs the loop missed 1520 deadlines and 9671 commands in 20 s, and tracking before
    # and after the outage was the machine's noise (median 2.8 and 5.7 mrad)
    proc = start_script('bringup.py', [
        '--clock', 'wall', '--realtime', realtime_flag(), '--duration', duration_s,
        '--domain-id', domain_id, '--quiet', '--run-dir', run_dir,
        '--summary-json', summary_path, '--config', config],
        domain_id, merge_stderr=True)
    out = Output(proc)
    tester = RosTester(domain_id)
    try:
        from diagnostic_msgs.msg import DiagnosticArray
        diagnostics = tester.collect(DiagnosticArray, '/diagnostics')
        tester.spin_until(lambda: proc.poll() is not None or int(diagnostics_of(
            diagnostics, 'plant').get('tick', -1)) >= KILL_AT_TICK, timeout=90.0)
        assert proc.poll() is None and int(diagnostics_of(diagnostics, 'plant').get(
            'tick', -1)) >= KILL_AT_TICK, out.text
        kill_9(str(run_dir), MODULES[victim])
        if not auto_resume:
            out.wait_for('the arm stays held until the operator resumes', 60.0)
            status = run_script('estop.py', ['status', '--domain-id', domain_id], domain_id,
                                timeout=60)
            assert 'held after an outage' in status.stdout, status.stdout + out.text
            answer = ''
            for _ in range(10):        # refused while the arm is not at rest
                answer = run_script('estop.py', ['resume', '--domain-id', domain_id],
                                    domain_id, timeout=60).stdout
                if '/plant/resume: done: resumed' in answer:
                    break
            assert '/plant/resume: done: resumed' in answer, answer
        proc.wait(timeout=120)
    finally:
        tester.close()
        stop(proc, str(run_dir))
        out.thread.join(timeout=10)
    return proc.returncode, out.text, load_json(summary_path), load_tick_log(run_dir, 'plant')


def check_the_outage(code: int, text: str, summary: dict, plant: dict, victim: str,
                     resumed_by: str, duration_s: float) -> None:
    # the run finished (a watchdog trip is a safety event: exit 3) with the outage named
    assert code in (0, 3), text
    assert f'node "{victim}" killed by signal SIGKILL' in text, text
    [outage] = summary['outages']
    assert outage['node'] == victim and outage['cause'] == 'killed by signal SIGKILL', outage
    assert outage['resumed'] and outage['resumed_by'].startswith(resumed_by), outage
    assert outage['ticks_held'] > 0 and outage['held_s'] > 0, outage
    # the TRUE arm, from the plant's log: from where the stop began until the resume
    start, end = outage['tick_start'], outage['tick_end']
    q = plant['position_rad']
    moved = float(np.max(np.abs(q[start:end] - q[start])))
    assert moved <= MAX_MOVE_RAD, (moved, outage)
    assert outage['max_move_rad'] == pytest.approx(moved, abs=1e-3)
    # tracking: the true arm against the scenario's reference, before and after
    cfg = load_config()
    reference = Reference(cfg.scenario)
    ticks = np.arange(len(plant['t_s']))
    qd = np.array([reference.sample_values(k * cfg.dt_s)[0] for k in ticks])
    error = np.linalg.norm(q - qd, axis=1)

    def median(first: int, last: int) -> float:
        window = error[first:last]
        window = window[np.isfinite(window)]
        assert len(window) > 500, f'no tracking to judge in ticks {first}..{last}'
        return float(np.median(window))
    # the median, not the rms: the question is whether tracking came back, and a stall of
    # a loaded machine puts a burst into an rms (CI, loaded: rms 1.8 mrad before, 7.6 after)
    before = median(2000, start)
    after = median(end + 1000, int(duration_s * 1000))
    print(f'{victim}: held {outage["held_s"]} s, the arm moved {moved:.4f} rad; median '
          f'error before {before:.5f} rad, after {after:.5f} rad')
    assert after <= 2.0 * before, (before, after, outage)


@pytest.mark.parametrize('victim', ['controller', 'observer'])
def test_a_killed_node_comes_back_and_the_run_resumes_by_itself(tmp_path, domain_id, victim):
    code, text, summary, plant = run_with_a_kill(tmp_path, domain_id, victim, True, 20.0)
    check_the_outage(code, text, summary, plant, victim, 'bringup', 20.0)
    assert 'resumed (safety.outage.auto_resume)' in text, text


def test_a_killed_controller_stays_held_until_the_console_resumes(tmp_path, domain_id):
    code, text, summary, plant = run_with_a_kill(tmp_path, domain_id, 'controller', False,
                                                 30.0)
    check_the_outage(code, text, summary, plant, 'controller', 'operator', 30.0)
    assert 'resumed (safety.outage.auto_resume)' not in text
