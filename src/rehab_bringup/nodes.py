"""The node table: every node of the graph, the module that runs it and its class.

The one place that maps a node name to code; bringup, the composed process, the
soak and the tests all read it.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

from rehab_bringup.supervisor import NodeSpec
from rehab_config.registry import lookup
from rehab_msgs_py import contract
from rehab_msgs_py.contract import REFERENCE_RESEND_TICKS
from rehab_recording.bag_format import tapped_topics

__all__ = ['NodeEntry', 'NODES', 'GRAPH_NODES', 'RT_PRIORITY', 'module_of',
           'name_of_module', 'node_class', 'graph_readers', 'node_specs',
           'managed_names', 'plant_start_parameters', 'readers_parameter', 'realtime']


class NodeEntry(NamedTuple):
    module: str        # python -m <module> runs it as its own process
    cls: str           # the rclpy Node subclass, for the composed process


NODES: dict[str, NodeEntry] = {
    'plant': NodeEntry('rehab_robot.node', 'RobotNode'),
    'reference': NodeEntry('rehab_controller.reference_node', 'ReferenceNode'),
    'observer': NodeEntry('rehab_observer.node', 'ObserverNode'),
    'controller': NodeEntry('rehab_controller.node', 'ControllerNode'),
    'recorder': NodeEntry('rehab_recording.recorder_node', 'RecorderNode'),
    'live': NodeEntry('rehab_live.bridge_node', 'LiveBridgeNode'),
}
COMPOSED_MODULE = 'rehab_bringup.composed'
GRAPH_NODES = ('plant', 'reference', 'observer', 'controller')


def module_of(name: str) -> str:
    return NODES[name].module


def name_of_module(module: str) -> str | None:
    """Node name of a module (``'composed'`` for the composed process), else None."""
    if module == COMPOSED_MODULE:
        return 'composed'
    return next((n for n, e in NODES.items() if e.module == module), None)


def node_class(name: str) -> type:
    entry = NODES[name]
    return getattr(importlib.import_module(entry.module), entry.cls)


def graph_readers(mode: str, clock: str, names: Iterable[str]) -> dict[str, int]:
    """Readers among ``names`` (plus the plant, always) of every topic whose first
    message must not be lost, per topic: a lost one stalls the lockstep or leaves a
    gap in the bag.  Each node's activation waits until its own writers have matched
    this many readers (the plant's: before tick 0; rehab_node_base.readiness).

    Only the writer's own match count says a sample will be delivered; the graph's
    discovery count (``count_subscribers``) can already see a reader that our writer
    has not matched yet, and a recorder or viewer can stand in for the one that
    matters.  Both made the lockstep lose sample 0 and wait forever."""
    names = set(names)
    law = lookup(mode)
    estimate = law.uses_velocity_estimate       # the observer runs, the controller reads it
    wrench = {contract.WRENCH} if law.uses_force else set()
    sim_clock = {contract.CLOCK} if clock == 'sim' else set()
    reads = {
        'plant': {contract.COMMANDS},
        # sim: the reference follows /clock; wall: it takes one sample for tick 0
        'reference': sim_clock or {contract.JOINT_STATES},
        'observer': {contract.JOINT_STATES} if estimate else set(),
        'controller': {contract.REFERENCE} | wrench | (
            {contract.OBSERVER_STATES} if estimate else {contract.JOINT_STATES}),
        # less the per-tick topics it reads from our writers' taps (the wall clock)
        'recorder': ({contract.JOINT_STATES, contract.GROUND_TRUTH, contract.WRENCH,
                      contract.REFERENCE, contract.COMMANDS} | sim_clock | (
            {contract.OBSERVER_STATES} if estimate else set()))
        - set(tapped_topics(mode, clock, plant_is_ours=True)),
    }
    counts: dict[str, int] = {}
    for name in sorted(names | {'plant'}):
        for topic in sorted(reads.get(name, ())):
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def readers_parameter(readers: dict[str, int]) -> str:
    """``runtime.expect_readers``: ``'/joint_states=2,/clock=1'``."""
    return ','.join(f'{t}={n}' for t, n in readers.items())


def plant_start_parameters(mode: str, clock: str, names: Iterable[str]) -> dict[str, str]:
    """Every node's ``runtime.expect_readers`` for a graph of the plant and these
    other nodes."""
    return {'runtime.expect_readers': readers_parameter(
        graph_readers(mode, clock, list(names)))}


def managed_names(specs) -> list[str]:
    """The managed nodes these processes run (a composed process runs several)."""
    out = []
    for spec in specs:
        modules = spec.parameters.get('runtime.modules')
        out += [name_of_module(m) for m in modules.split(',')] if modules else [spec.name]
    return out


def node_specs(args, cfg, params_file: Path, run_dir: Path) -> list[NodeSpec]:
    uses_observer = cfg.law.uses_velocity_estimate
    names = ['reference', 'controller'] + (['observer'] if uses_observer else [])
    # No node takes rclpy's /clock subscription (use_sim_time): they pair by stamp,
    # and /clock at 1 kHz to every node would cost a delivery per node and tick.
    # runtime.autostart false: bringup's lifecycle manager configures and activates them
    common = {'runtime.clock': args.clock, 'runtime.log_dir': str(run_dir),
              'use_sim_time': 'false', 'runtime.autostart': 'false'}
    if args.cpus:
        common['runtime.rt_cpus'] = args.cpus
    start = plant_start_parameters(cfg.run.mode, args.clock, names)
    # every node's writers wait for the graph's readers at its activation
    common.update(start)
    plant = {**common, 'runtime.backend': args.plant}
    if args.clock == 'sim':   # the reference node needs sim time only every 50 ticks
        plant['runtime.clock_period_ticks'] = str(REFERENCE_RESEND_TICKS)
    ours = names if args.plant == 'external' else ['plant', *names]
    if args.composed:
        modules = ','.join(module_of(n) for n in ours)
        return [NodeSpec('composed', COMPOSED_MODULE, [params_file],
                         {**plant, 'runtime.modules': modules, **realtime(args, 'composed')},
                         may_exit=True)]
    specs = [NodeSpec(name, module_of(name), [params_file],
                      {**common, **realtime(args, name)}) for name in names]
    if args.plant != 'external':
        # the robot side, with the backend of --plant (rehab_hardware.BACKENDS)
        specs.append(NodeSpec('plant', module_of('plant'), [params_file],
                              {**plant, **realtime(args, 'plant')}, may_exit=True))
    return specs


# SCHED_FIFO priorities: the plant's loop above the critical path above the rest.
# The recorder below them all (its DDS threads too), above the normal scheduler.  Not
# above the control path: its receive threads' work grows with the samples waiting in
# its readers, and at 75 they took a third of a core from the controller and the
# observer in the hour's soak, which ended in a limit stop (docs/reference/clocks.md,
# "The recorder").
RT_PRIORITY = {'plant': 80, 'composed': 80, 'observer': 70, 'controller': 70, 'reference': 60,
               'recorder': 40}


def realtime(args, name: str) -> dict[str, str]:
    """runtime.rt_* of one node process (docs/reference/clocks.md, "--clock wall")."""
    on = args.realtime == 'on' or (args.realtime == 'auto' and args.clock == 'wall')
    if not on or name not in RT_PRIORITY:
        return {}
    params = {'runtime.rt_priority': str(RT_PRIORITY[name]), 'runtime.rt_lock_memory': 'true'}
    if args.rt_cpus and name in ('plant', 'composed'):
        params['runtime.rt_cpus'] = args.rt_cpus
    return params
