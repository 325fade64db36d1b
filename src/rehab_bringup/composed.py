"""Run several rehab nodes in one process on one executor (like ros2 composition).

    python -m rehab_bringup.composed --ros-args --params-file config/rehab.yaml \
        -p runtime.modules:=rehab_robot.node,rehab_controller.node,...

The nodes talk over DDS exactly as they do in separate processes; only the process
boundary (and its context switches) is gone.  A recorder, if listed, always comes
last: its end_run (which takes what is left and closes the bag) then runs after
the plant's, which publishes /rehab/run_info.
"""
from __future__ import annotations

import sys
from typing import NoReturn

from rehab_bringup.nodes import NODES, name_of_module, node_class
from rehab_node_base.process import run_nodes


def _modules_from_args(args: list[str]) -> list[str]:
    for i, arg in enumerate(args):
        if arg == '-p' and i + 1 < len(args) and args[i + 1].startswith('runtime.modules:='):
            return args[i + 1].split(':=', 1)[1].split(',')
    raise SystemExit('error: [composed] expected -p runtime.modules:=<module,...>')


def main(args=None) -> NoReturn:
    args = sys.argv if args is None else args
    names = []
    for module_name in _modules_from_args(args):
        name = name_of_module(module_name)
        if name is None or name == 'composed':
            known = sorted(e.module for e in NODES.values())
            raise SystemExit(f'error: [composed] unknown node module {module_name!r}; '
                             f'known: {known}')
        names.append(name)
    names.sort(key=lambda n: n == 'recorder')          # the recorder stops last
    return run_nodes([(name, node_class(name)) for name in names], args)


if __name__ == '__main__':
    raise SystemExit(main())
