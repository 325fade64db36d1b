"""bringup's respawn policy (rehab_bringup.respawn), without processes: which deaths are
restarted, the limit of restarts per minute, the hold first, the resume only when
configured, and the summary's outages.  Tier 1."""
from __future__ import annotations

import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from rehab_bringup.respawn import Respawner, describe_outages, outage_report
from rehab_bringup.supervisor import NodeDied, NodeSpec


class Proc:
    def __init__(self, name: str, log_dir: Path):
        self.name, self.spec = name, NodeSpec(name, f'mod.{name}', [], {'runtime.clock': 'wall'})
        self.stderr_path = log_dir / f'{name}.log'
        self.stderr_path.write_text('its last words\n')

    def close(self) -> None:
        pass

    def tail(self, lines: int = 3) -> str:
        return 'its last words'


class Graph:
    """The supervisor, lifecycle manager and robot side's services, recorded."""

    def __init__(self, tmp_path: Path, hold_ok: bool = True):
        self.tmp_path, self.hold_ok = tmp_path, hold_ok
        self.nodes, self.started, self.brought_up, self.calls = [], [], [], []
        self.spin_for = lambda s: None

    def start(self, spec):
        self.started.append(spec)
        proc = Proc(spec.name, self.tmp_path)
        self.nodes.append(proc)
        return proc

    def bring_up(self, names):
        self.brought_up.append(list(names))

    def call(self, name: str, timeout_s: float):
        self.calls.append(name)
        return (self.hold_ok, 'held') if name == '/plant/hold' else (True, 'resumed after: x')


def respawner(graph: Graph, auto_resume: bool, limit: int = 3) -> Respawner:
    params = SimpleNamespace(auto_resume=auto_resume, max_restarts_per_minute=limit)
    return Respawner(graph, graph, graph.call, lambda: [], params, log=lambda m: None)


def test_a_dead_controller_is_held_restarted_configured_and_activated(tmp_path):
    graph = Graph(tmp_path)
    r = respawner(graph, auto_resume=False)
    dead = graph.start(NodeSpec('controller', 'mod.controller', [], {'runtime.clock': 'wall'}))
    graph.started.clear()
    assert r.takes(dead, -signal.SIGKILL)
    assert graph.calls == ['/plant/hold']                  # held first; no resume
    assert graph.started[0].parameters['runtime.respawned'] == 'true'
    assert graph.brought_up == [['controller']] and dead not in graph.nodes
    assert (tmp_path / 'controller.died-1.log').read_text() == 'its last words\n'
    [o] = r.outages
    assert (o.node, o.cause, o.resumed_s) == ('controller', 'killed by signal SIGKILL', None)


def test_the_automatic_resume_is_a_configured_choice(tmp_path):
    graph = Graph(tmp_path)
    r = respawner(graph, auto_resume=True)
    assert r.takes(graph.start(NodeSpec('observer', 'm', [], {})), 1)
    assert graph.calls == ['/plant/hold', '/plant/resume']
    assert r.outages[0].cause == 'exited with code 1'
    assert r.outages[0].resumed_by == 'bringup (safety.outage.auto_resume)'


def test_the_robot_side_and_the_reference_are_not_restarted(tmp_path):
    graph = Graph(tmp_path)
    r = respawner(graph, auto_resume=True)
    for name in ('plant', 'reference', 'recorder'):
        assert not r.takes(Proc(name, tmp_path), -9)
    assert graph.calls == [] and r.outages == []


def test_one_death_more_than_the_limit_a_minute_ends_the_session(tmp_path):
    graph = Graph(tmp_path)
    r = respawner(graph, auto_resume=True, limit=2)
    for _ in range(2):
        assert r.takes(graph.nodes[-1] if graph.nodes else graph.start(
            NodeSpec('controller', 'm', [], {})), -9)
    with pytest.raises(NodeDied, match='2 restarts in the last minute already'):
        r.takes(graph.nodes[-1], -9)


def test_a_hold_the_robot_side_does_not_confirm_ends_the_session(tmp_path):
    graph = Graph(tmp_path, hold_ok=False)
    with pytest.raises(NodeDied, match='did not confirm the hold'):
        respawner(graph, auto_resume=True).takes(Proc('controller', tmp_path), -9)
    assert graph.started == []


def test_the_summary_joins_bringups_record_with_the_robot_sides():
    from rehab_bringup.respawn import Outage
    report = outage_report([Outage('controller', 'killed by signal SIGKILL', 5.2, 9.0, 9.1,
                                   'bringup (safety.outage.auto_resume)')],
                           [{'tick_start': 5210, 'tick_end': 9100, 'ticks_held': 3890,
                             'max_move_rad': 0.012}], 0.001)
    assert report == [{'node': 'controller', 'cause': 'killed by signal SIGKILL',
                       'died_s': 5.2, 'restart_s': 3.8, 'resumed': True,
                       'resumed_by': 'bringup (safety.outage.auto_resume)', 'held_s': 3.89,
                       'ticks_held': 3890, 'tick_start': 5210, 'tick_end': 9100,
                       'max_move_rad': 0.012}]
    assert describe_outages(report) == [
        'outage: controller killed by signal SIGKILL at 5.2 s: back in 3.8 s, held 3.890 s '
        '(3890 ticks), resumed by bringup (safety.outage.auto_resume); the arm moved '
        '0.0120 rad']
