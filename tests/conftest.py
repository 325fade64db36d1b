"""Fixtures shared by the graph tests."""
from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple

import pytest

from graphutil import assert_same_summary, load_json, new_domain_id, run_script

# what a lockstep graph run may differ in from the offline run of the same arguments
NOT_COMPARED = ('clock', 'wall_time_s', 'real_time_factor')


@pytest.fixture
def domain_id() -> int:
    """This test's own ROS domain (see graphutil.new_domain_id)."""
    return new_domain_id()


class GraphRun(NamedTuple):
    summary: dict       # the graph's summary, equal to the offline run's (NOT_COMPARED aside)
    run_dir: Path       # its node logs


@pytest.fixture
def graph_matches_offline(tmp_path, domain_id):
    """``run(args, graph_args=())``: simulate.py with ``args``, then the lockstep graph
    (bringup.py) with ``args`` and ``graph_args``; both must succeed and give the same
    summary.  Returns the graph's summary and run directory for further checks."""
    def run(args: list[str], graph_args: list[str] = ()) -> GraphRun:
        offline = run_script('simulate.py', [*args, '--quiet', '--summary-json',
                                             str(tmp_path / 'offline.json')], domain_id)
        assert offline.returncode == 0, offline.stderr
        run_dir = tmp_path / 'run'
        graph = run_script('bringup.py', [*args, *graph_args, '--quiet', '--domain-id',
                                          str(domain_id), '--run-dir', str(run_dir),
                                          '--summary-json', str(tmp_path / 'graph.json')],
                           domain_id)
        assert graph.returncode == 0, graph.stdout + graph.stderr
        summary = load_json(tmp_path / 'graph.json')
        assert_same_summary(load_json(tmp_path / 'offline.json'), summary, skip=NOT_COMPARED)
        return GraphRun(summary, run_dir)
    return run


@functools.cache
def _claims_domains(module_file: str) -> bool:
    return 'new_domain_id()' in Path(module_file).read_text()


def pytest_collection_modifyitems(items) -> None:
    """A test that needs a ROS domain starts ROS processes: it is a graph test, whether
    or not it says so (``make check`` leaves graph tests out)."""
    for item in items:
        module_file = getattr(getattr(item, 'module', None), '__file__', None)
        needs_domain = 'domain_id' in getattr(item, 'fixturenames', ()) or (
            module_file is not None and _claims_domains(module_file))
        if needs_domain and not item.get_closest_marker('graph'):
            item.add_marker(pytest.mark.graph)
