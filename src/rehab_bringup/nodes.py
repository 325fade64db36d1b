"""The node table: every node of the graph, the module that runs it and its class.

The one place that maps a node name to code; bringup, the composed process, the
soak and the tests all read it.
"""
from __future__ import annotations

import importlib
from typing import NamedTuple

__all__ = ['NodeEntry', 'NODES', 'module_of', 'name_of_module', 'node_class']


class NodeEntry(NamedTuple):
    module: str        # python -m <module> runs it as its own process
    cls: str           # the rclpy Node subclass, for the composed process


NODES: dict[str, NodeEntry] = {
    'plant': NodeEntry('rehab_plant.node', 'PlantNode'),
    'reference': NodeEntry('rehab_controller.reference_node', 'ReferenceNode'),
    'observer': NodeEntry('rehab_observer.node', 'ObserverNode'),
    'controller': NodeEntry('rehab_controller.node', 'ControllerNode'),
    'recorder': NodeEntry('rehab_recording.recorder_node', 'RecorderNode'),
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
