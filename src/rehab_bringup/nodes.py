"""The node table: every node of the graph, the module that runs it and its class.

The one place that maps a node name to code; bringup, the composed process, the
soak and the tests all read it.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable
from typing import NamedTuple

from rehab_msgs_py import contract

__all__ = ['NodeEntry', 'NODES', 'module_of', 'name_of_module', 'node_class',
           'plant_readers', 'plant_start_parameters']


class NodeEntry(NamedTuple):
    module: str        # python -m <module> runs it as its own process
    cls: str           # the rclpy Node subclass, for the composed process


NODES: dict[str, NodeEntry] = {
    'plant': NodeEntry('rehab_plant.node', 'PlantNode'),
    'reference': NodeEntry('rehab_controller.reference_node', 'ReferenceNode'),
    'observer': NodeEntry('rehab_observer.node', 'ObserverNode'),
    'controller': NodeEntry('rehab_controller.node', 'ControllerNode'),
    'recorder': NodeEntry('rehab_recording.recorder_node', 'RecorderNode'),
    'live': NodeEntry('rehab_live.bridge_node', 'LiveBridgeNode'),
}
COMPOSED_MODULE = 'rehab_bringup.composed'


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


def plant_readers(mode: str, clock: str, names: Iterable[str]) -> dict[str, int]:
    """Readers of the plant's topics among ``names`` whose first message must not be
    lost (a lost one stalls the lockstep or leaves a gap in the bag), per topic: what
    the plant waits for before tick 0."""
    wrench = {contract.WRENCH} if mode == 'model_based' else set()
    sim_clock = {contract.CLOCK} if clock == 'sim' else set()
    reads = {
        # sim: the reference follows /clock; wall: it takes one sample for tick 0
        'reference': sim_clock or {contract.JOINT_STATES},
        'observer': {contract.JOINT_STATES} if mode == 'output_feedback' else set(),
        'controller': ({contract.JOINT_STATES} if mode != 'output_feedback' else set()) | wrench,
        'recorder': {contract.JOINT_STATES, contract.GROUND_TRUTH, contract.WRENCH} | sim_clock,
    }
    counts: dict[str, int] = {}
    for name in names:
        for topic in sorted(reads.get(name, ())):
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def plant_start_parameters(mode: str, clock: str, names: Iterable[str]) -> dict[str, str]:
    """The plant's ``runtime.expect_ready`` and ``runtime.expect_readers`` for a graph
    of these other nodes."""
    names = list(names)
    readers = plant_readers(mode, clock, names)
    return {'runtime.expect_ready': ','.join(names),
            'runtime.expect_readers': ','.join(f'{t}={n}' for t, n in readers.items())}
