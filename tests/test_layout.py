"""The layout is the architecture: each package imports only packages above it.

Tier 1, no ROS graph.  Order, top to bottom (docs/reference/layout.md):

    rehab_msgs_py        the contract: topic names, QoS, codecs, validation, errors
    rehab_config         the parameter schema and loader
    rehab_analysis       summary, figures, reports, the paper's claims
    rehab_safety         stop law, stamp gate, safety events (pure; beside rehab_analysis)
    rehab_node_base      what every node shares (rclpy): the managed-node lifecycle and the
                         small parts a node composes (counters, diagnostics, e-stop input,
                         publisher watch, sample checks, run log, the arm side)
    rehab_plant, rehab_observer, rehab_controller   the components, each with its node
    rehab_mujoco         the arm on MuJoCo: URDF, plant, driver node (beside rehab_plant)
    rehab_canopen        CiA 402 drives over CANopen: backend and emulated drives (beside it)
    rehab_closed_loop, rehab_recording, rehab_live  the tick/offline engine; bags; live view
    rehab_bringup        node table, CLI, supervisor, composed mode
    rehab_sweep          parameter sweeps over the offline engine (in process or Dask), maps

The allowed sideways imports: the model-based law is given the plant model
(``rehab_controller`` -> ``rehab_plant.dynamics``); the emulated CANopen drives move the
simulated arm (``rehab_canopen.emulator`` -> ``rehab_plant.plant``, ``.actuation``).
"""
from __future__ import annotations

import ast
import functools
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / 'src'
ROOT = SRC.parent
RANK = {
    'rehab_msgs_py': 0, 'rehab_config': 1, 'rehab_analysis': 2, 'rehab_safety': 2,
    'rehab_hardware': 2,
    'rehab_node_base': 3,
    'rehab_plant': 4, 'rehab_observer': 4, 'rehab_controller': 4, 'rehab_mujoco': 4,
    'rehab_canopen': 4,
    'rehab_robot': 5,
    'rehab_closed_loop': 5, 'rehab_recording': 5, 'rehab_live': 5, 'rehab_bringup': 6,
    'rehab_sweep': 7,
}
ALLOWED_SIDEWAYS = {('rehab_controller', 'rehab_plant.dynamics'),
                    # the emulated drives' motors are the simulated arm (not the backend)
                    ('rehab_canopen', 'rehab_plant.plant'),
                    ('rehab_canopen', 'rehab_plant.actuation')}


def imports_of(path: Path) -> set[str]:
    """Every rehab_* module a file imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f'{node.module}.{a.name}' for a in node.names)
    return {m for m in found if m.split('.')[0] in RANK}


@functools.cache          # read by several tests; never mutated
def module_graph() -> dict[str, set[str]]:
    graph = {}
    for path in SRC.glob('rehab_*/*.py'):
        name = '.'.join(path.relative_to(SRC).with_suffix('').parts)
        graph[name.removesuffix('.__init__')] = imports_of(path)
    # keep only edges to real modules (``from pkg.mod import name`` adds pkg.mod.name)
    return {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}


def layering_violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for module, deps in graph.items():
        pkg = module.split('.')[0]
        for dep in deps:
            dep_pkg = dep.split('.')[0]
            if dep_pkg == pkg or RANK[dep_pkg] < RANK[pkg] or (pkg, dep) in ALLOWED_SIDEWAYS:
                continue
            out.append(f'{module} imports {dep} ({dep_pkg} is not above {pkg})')
    return sorted(out)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 'open'
        for dep in sorted(graph[node]):
            if state.get(dep) == 'open':
                found.append(path[path.index(dep):] + [dep] if dep in path else [node, dep])
            elif dep not in state:
                visit(dep, [*path, dep])
        state[node] = 'done'

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def test_every_package_is_ranked():
    packages = {p.name for p in SRC.iterdir() if (p / '__init__.py').exists()}
    assert packages == set(RANK), packages ^ set(RANK)


def test_no_package_imports_one_below_it():
    assert layering_violations(module_graph()) == []


def test_no_import_cycle():
    assert cycles(module_graph()) == []


# The MuJoCo driver is written against the driver contract only: a driver that borrowed
# the simulated plant's, the controller's or the observer's code would not test it.
CONTRACT_ONLY = {'rehab_mujoco': ('rehab_plant', 'rehab_controller', 'rehab_observer')}


def contract_violations(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f'{module} imports {dep}' for module, deps in graph.items()
                  for dep in deps
                  if dep.split('.')[0] in CONTRACT_ONLY.get(module.split('.')[0], ()))


def test_the_mujoco_driver_uses_only_the_contract():
    assert contract_violations(module_graph()) == []
    assert contract_violations({'rehab_mujoco.x': {'rehab_plant.dynamics'}}) == [
        'rehab_mujoco.x imports rehab_plant.dynamics']


def test_the_checks_catch_a_backwards_import_and_a_cycle():
    bad = {'rehab_plant.node': {'rehab_closed_loop.loop'}, 'rehab_closed_loop.loop': set(),
           'rehab_recording.bag': {'rehab_recording.recorder_node'},
           'rehab_recording.recorder_node': {'rehab_recording.bag'}}
    assert layering_violations(bad) == [
        'rehab_plant.node imports rehab_closed_loop.loop '
        '(rehab_closed_loop is not above rehab_plant)']
    assert cycles(bad) == [['rehab_recording.bag', 'rehab_recording.recorder_node',
                            'rehab_recording.bag']]


# Offline analysis and the numerical cores must run without ROS.
ROS_FREE = ['rehab_msgs_py.contract', 'rehab_msgs_py.validation', 'rehab_config.schema',
            'rehab_analysis.summary', 'rehab_analysis.graph_log', 'rehab_analysis.report',
            'rehab_plant.plant', 'rehab_observer.high_gain', 'rehab_controller.controller',
            'rehab_closed_loop.loop', 'rehab_recording.bag', 'rehab_recording.bag_format',
            'rehab_live.schemas', 'rehab_safety.stop', 'rehab_node_base.running_stats',
            'rehab_node_base.exit_protocol', 'rehab_mujoco.robot_description',
            'rehab_mujoco.plant', 'rehab_closed_loop.plants', 'rehab_node_base.counters',
            'rehab_node_base.run_log', 'rehab_node_base.sample_checks',
            'rehab_recording.cdr_peek', 'rehab_recording.fast_mcap',
            'rehab_controller.state_input']


ROS_PACKAGES = ('rclpy', 'sensor_msgs', 'std_msgs', 'rosidl_runtime_py')
# One interpreter imports the modules in turn and names the first after which a ROS
# package is loaded: none before it brought one in, so that module did.  (One process,
# not one per module: each start re-execs through ros_wheels_bootstrapper.)
FIRST_ROS_IMPORTER = f"""
import importlib, sys
for module in sys.argv[1:]:
    importlib.import_module(module)
    bad = sorted(m for m in sys.modules if m.split('.')[0] in {ROS_PACKAGES!r})
    if bad:
        print(module, bad)
        sys.exit(3)
"""


def first_ros_importer(modules: list[str]) -> str:
    """'' when none of ``modules`` imports ROS, else the first that does and what."""
    result = subprocess.run([sys.executable, '-c', FIRST_ROS_IMPORTER, *modules],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode in (0, 3), result.stderr     # 1: an import failed
    return result.stdout.strip()


def test_the_ros_free_modules_do_not_import_rclpy():
    assert first_ros_importer(ROS_FREE) == ''


def test_the_rclpy_check_names_the_first_module_that_imports_it():
    found = first_ros_importer(['rehab_msgs_py.contract', 'rehab_node_base.node',
                                'rehab_config.schema'])
    assert found.startswith('rehab_node_base.node ['), found
    assert "'rclpy'" in found


# Small parts instead of one base class: a node file is a thin adapter (issue 17: about
# 150 lines; the base node, what every node shares, under 200).
NODE_FILE_LINES = 155
BASE_NODE_LINES = 200


def node_files() -> list[Path]:
    return sorted([*SRC.glob('rehab_*/node.py'), *SRC.glob('rehab_*/*_node.py')])


def test_node_files_stay_small():
    sizes = {str(p.relative_to(SRC)): len(p.read_text().splitlines()) for p in node_files()}
    assert len(sizes) >= 7, sizes     # plant (any backend), reference, observer, controller,
    #                                      recorder, live, and the base
    limit = {'rehab_node_base/node.py': BASE_NODE_LINES}
    assert {p: n for p, n in sizes.items() if n > limit.get(p, NODE_FILE_LINES)} == {}


def test_no_node_reads_its_own_dict():
    """No init-order tricks (``self.__dict__.get(...)``) in the nodes or their base."""
    found = [str(p.relative_to(SRC)) for p in [*node_files(), *SRC.glob('rehab_node_base/*.py')]
             if '__dict__' in p.read_text()]
    assert found == []


# A backend only reads and writes its hardware: every duty of the driver contract is the
# robot side's (rehab_robot), written once.  So a backend imports no safety code and
# names none of those duties.
SAFETY_PACKAGES = ('rehab_safety', 'rehab_robot', 'rehab_node_base')
SAFETY_WORDS = ('clamp', 'clip', 'watchdog', 'estop', 'limit', 'timeout', 'stop_torque')


def backend_files() -> list[Path]:
    from rehab_hardware.interface import BACKENDS
    files = [SRC / Path(*target.partition(':')[0].split('.')).with_suffix('.py')
             for target in BACKENDS.values()]
    return [p for p in files if p.exists()] + [ROOT / 'examples' / 'serial_backend.py']


def safety_code_in(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    found = [f'imports {m}' for m in imports_of(path) if m.split('.')[0] in SAFETY_PACKAGES]
    for node in ast.walk(tree):
        name = (node.id if isinstance(node, ast.Name) else node.attr
                if isinstance(node, ast.Attribute) else node.name
                if isinstance(node, ast.FunctionDef | ast.ClassDef) else None)
        if name and any(w in name.lower() for w in SAFETY_WORDS):
            found.append(f'names {name}')
    return sorted(set(found))


def test_a_backend_holds_no_safety_code():
    files = backend_files()
    assert len(files) >= 3, files                  # sim, mujoco and the serial example
    assert {str(p.relative_to(ROOT)): safety_code_in(p) for p in files
            if safety_code_in(p)} == {}


def test_the_backend_check_finds_safety_code(tmp_path):
    bad = tmp_path / 'backend.py'
    bad.write_text('from rehab_safety.stop import ControlledStop\n'
                   'def write(torque):\n    torque = clip(torque, -LIMIT, LIMIT)\n')
    assert safety_code_in(bad) == ['imports rehab_safety.stop',
                                   'imports rehab_safety.stop.ControlledStop',
                                   'names LIMIT', 'names clip']
