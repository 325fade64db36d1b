"""Tier 3: a node whose work is written cannot fail the run, whatever its teardown does.

The reference node of a real graph is made to hang in ``Node.destroy_node`` holding the
GIL, as rclpy's ``destroy_when_not_in_use`` was seen to in CI.  The run still passes,
with the hang shown and counted; a node killed before it wrote its log leaves a
summary made from the others, marked incomplete and naming it.
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from graphutil import load_json, processes_mentioning, run_script, start_script, stop

pytestmark = pytest.mark.graph

# Loaded by every Python process of the run (PYTHONPATH): once rclpy.node is imported,
# the node named 'reference' blocks in destroy_node in C, with the GIL held, for ever.
HANG_IN_DESTROY_NODE = '''
import importlib.abc, importlib.machinery, sys

class _PatchRclpyNode(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != 'rclpy.node':
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        run_module = spec.loader.exec_module

        def exec_module(module):
            run_module(module)
            destroy = module.Node.destroy_node

            def destroy_node(self):
                if self.get_name() == 'reference':
                    import ctypes
                    while True:
                        ctypes.PyDLL(None).sleep(60)     # GIL held
                return destroy(self)
            module.Node.destroy_node = destroy_node
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, _PatchRclpyNode())
'''


def test_a_node_hung_in_teardown_after_its_work_gives_a_passing_run_with_a_warning(
        tmp_path, domain_id, monkeypatch):
    hook = tmp_path / 'hook'
    hook.mkdir()
    (hook / 'sitecustomize.py').write_text(HANG_IN_DESTROY_NODE)
    monkeypatch.setenv('PYTHONPATH', str(hook))
    run = run_script('bringup.py', ['--mode', 'output_feedback', '--duration', '2',
                                    '--settle', '1', '--quiet', '--domain-id', str(domain_id),
                                    '--run-dir', str(tmp_path / 'run'),
                                    '--summary-json', str(tmp_path / 'summary.json')],
                     domain_id, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'node "reference" hung in rclpy teardown after its work was written' in run.stderr
    summary = load_json(tmp_path / 'summary.json')
    assert summary['teardown_hangs'] == {'reference': 1}
    assert 'incomplete' not in summary
    # the node's own watchdog wrote where it hung
    assert 'destroy_node' in (tmp_path / 'run' / 'reference.log').read_text()
    assert processes_mentioning(str(tmp_path)) == []


def test_a_killed_plant_still_leaves_a_summary_that_names_it(tmp_path, domain_id):
    run_dir = tmp_path / 'run'
    proc = start_script('bringup.py', ['--mode', 'output_feedback', '--duration', '30',
                                       '--settle', '1', '--domain-id', str(domain_id),
                                       '--run-dir', str(run_dir),
                                       '--summary-json', str(tmp_path / 'summary.json')],
                        domain_id, merge_stderr=True)
    try:
        plant_log = run_dir / 'plant.log'
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            text = plant_log.read_text(errors='replace') if plant_log.exists() else ''
            if 'time starts' in text:
                break
            time.sleep(0.2)
        time.sleep(3.0)                       # a few seconds of run for the others to log
        plant = [p for p in processes_mentioning(str(run_dir)) if 'rehab_robot.node' in p[1]]
        assert plant, 'no plant process'
        os.kill(plant[0][0], signal.SIGKILL)
        out, _ = proc.communicate(timeout=120)
    finally:
        stop(proc, str(run_dir))
    assert proc.returncode == 1, out
    summary = load_json(tmp_path / 'summary.json')
    assert summary['missing_logs'] == ['plant'], summary
    assert 'no log from plant' in summary['incomplete']
    assert summary['stable'] is False
    assert summary['ticks'] > 0               # the controller's view of the run
    assert 'safety' in summary
    assert processes_mentioning(str(tmp_path)) == []
