"""Run several rehab nodes in one process on one executor (like ros2 composition).

    python -m rehab_msgs_py.composed --ros-args --params-file config/rehab.yaml \
        -p runtime.modules:=rehab_plant.node,rehab_controller.node,...

Each listed module provides NODE_NAME and a node class factory (``main``'s node).
The nodes talk over DDS exactly as they do in separate processes; only the
process boundary (and its context switches) is gone.
"""
from __future__ import annotations

import importlib
import sys

from rehab_msgs_py.node_common import run_nodes

FACTORIES = {
    'rehab_plant.node': 'PlantNode',
    'rehab_controller.node': 'ControllerNode',
    'rehab_controller.reference_node': 'ReferenceNode',
    'rehab_observer.node': 'ObserverNode',
}


def _modules_from_args(args: list[str]) -> list[str]:
    for i, arg in enumerate(args):
        if arg == '-p' and i + 1 < len(args) and args[i + 1].startswith('runtime.modules:='):
            return args[i + 1].split(':=', 1)[1].split(',')
    raise SystemExit('error: [composed] expected -p runtime.modules:=<module,...>')


def main(args=None) -> int:
    args = sys.argv if args is None else args
    factories = []
    for module_name in _modules_from_args(args):
        if module_name not in FACTORIES:
            raise SystemExit(f'error: [composed] unknown node module {module_name!r}; '
                             f'known: {sorted(FACTORIES)}')
        module = importlib.import_module(module_name)
        factories.append((module.NODE_NAME, getattr(module, FACTORIES[module_name])))
    return run_nodes(factories, args)


if __name__ == '__main__':
    raise SystemExit(main())
