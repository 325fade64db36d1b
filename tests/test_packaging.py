"""Each package under src/ is an ament_python package that `colcon build` and `ros2 run` take.

Tier 1 checks the manifests against the code (every imported package is an exec
dependency).  Then the install layout is built twice into temporary prefixes, as
colcon does (``setup.py install --prefix``) and with colcon itself (colcon-core and
colcon-ros are test dependencies from PyPI), and checked where ``ros2 run`` looks:
``share/ament_index/resource_index/packages/<pkg>``, ``share/<pkg>/package.xml`` and
``lib/<pkg>/<executable>``.  Last, an installed executable is started the way
``ros2 run`` does (ament index lookup) and must join a real ROS graph.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from graphutil import ROOT, RosTester, graph_env, stop
from test_layout import SRC, imports_of

PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / '__init__.py').exists())
# what `ros2 run <package> <executable>` starts; the node table's modules
EXECUTABLES = {
    'rehab_robot': {'plant': 'rehab_robot.node'},
    'rehab_canopen': {'emulator': 'rehab_canopen.emulator'},
    'rehab_observer': {'observer': 'rehab_observer.node'},
    'rehab_controller': {'controller': 'rehab_controller.node',
                         'reference': 'rehab_controller.reference_node'},
    'rehab_recording': {'recorder': 'rehab_recording.recorder_node'},
    'rehab_live': {'live': 'rehab_live.bridge_node'},
    'rehab_bringup': {'bringup': 'rehab_bringup.bringup', 'composed': 'rehab_bringup.composed'},
}
ROS_PACKAGES = {'rclpy', 'sensor_msgs', 'std_msgs', 'trajectory_msgs', 'geometry_msgs',
                'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'rcl_interfaces'}
PY_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
           'matplotlib': 'python3-matplotlib', 'pydantic': 'python3-pydantic'}
SITE = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'


def manifest(pkg: str) -> ET.Element:
    return ET.parse(SRC / pkg / 'package.xml').getroot()


def top_level_imports(pkg: str) -> set[str]:
    import ast
    found = set()
    for path in (SRC / pkg).glob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split('.')[0])
    return found


@pytest.mark.parametrize('pkg', PACKAGES)
def test_manifest_is_format_3_ament_python_with_the_imported_packages(pkg):
    root = manifest(pkg)
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert root.findtext('export/build_type') == 'ament_python'
    assert (SRC / pkg / 'resource' / pkg).is_file()
    depends = {e.text for e in root.findall('exec_depend')}
    needed = {m.split('.')[0] for path in (SRC / pkg).glob('*.py')
              for m in imports_of(path)} - {pkg}
    imported = top_level_imports(pkg)
    needed |= imported & ROS_PACKAGES
    needed |= {key for module, key in PY_KEYS.items() if module in imported}
    assert needed <= depends, f'missing exec_depend: {sorted(needed - depends)}'


def copy_sources(dest: Path) -> Path:
    """src/ and config/ (setup.py of rehab_config installs ../../config)."""
    ignore = shutil.ignore_patterns('__pycache__', '*.egg-info', 'build')
    shutil.copytree(SRC, dest / 'src', ignore=ignore)
    shutil.copytree(ROOT / 'config', dest / 'config')
    return dest / 'src'


def check_ros2_run_layout(prefix_of) -> None:
    """``prefix_of(pkg)`` is the install prefix holding that package."""
    for pkg in PACKAGES:
        prefix = prefix_of(pkg)
        assert (prefix / 'share/ament_index/resource_index/packages' / pkg).is_file(), pkg
        assert (prefix / 'share' / pkg / 'package.xml').read_text() == \
            (SRC / pkg / 'package.xml').read_text()
        assert (prefix / SITE / pkg / '__init__.py').is_file()
        assert not (prefix / SITE / pkg / 'setup.py').exists()
        for exe in EXECUTABLES.get(pkg, {}):
            script = prefix / 'lib' / pkg / exe
            assert script.is_file() and os.access(script, os.X_OK), script
            assert f"'console_scripts','{exe}'" in script.read_text(), script
    assert (prefix_of('rehab_config') / 'share/rehab_config/config/rehab.yaml').is_file()
    # the robot description, generated from the config at build time
    from rehab_config.schema import load_config
    from rehab_mujoco.robot_description import urdf_from_config
    cfg = load_config()
    assert (prefix_of('rehab_mujoco') / 'share/rehab_mujoco/urdf/rehab_arm.urdf').read_text() \
        == urdf_from_config(cfg.robot, cfg.safety)


def python_path(prefixes: list[Path]) -> str:
    return os.pathsep.join(str(p / SITE) for p in prefixes)


def check_entry_points_import_from_install(prefixes: list[Path], cwd: Path) -> None:
    """The entry points resolve to the installed modules, and config is the installed one."""
    code = ('import importlib.metadata as md, rehab_config.schema as s\n'
            'eps = {e.name: e for e in md.entry_points(group="console_scripts")\n'
            '       if e.module.startswith("rehab_")}\n'
            'for e in eps.values(): assert callable(e.load()), e\n'
            'print(sorted(f"{e.name}={e.value}" for e in eps.values()))\n'
            'import sys; print(s.CONFIG_DIR); print(sys.modules[eps["plant"].module].__file__)')
    env = dict(os.environ, PYTHONPATH=python_path(prefixes))
    out = subprocess.run([sys.executable, '-c', code], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    entries, config_dir, plant_file = out.stdout.strip().splitlines()[-3:]
    expected = sorted(f'{exe}={module}:main' for table in EXECUTABLES.values()
                      for exe, module in table.items())
    assert entries == str(expected)
    assert any(config_dir == str(p / 'share/rehab_config/config') for p in prefixes), config_dir
    assert any(plant_file.startswith(str(p / SITE)) for p in prefixes), plant_file


@pytest.mark.slow
def test_setup_py_install_puts_marker_manifest_and_executables_where_ros2_run_looks(tmp_path):
    src = copy_sources(tmp_path / 'ws')
    prefix = tmp_path / 'install'
    for pkg in PACKAGES:
        out = subprocess.run([sys.executable, 'setup.py', 'install', '--prefix', str(prefix),
                              '--single-version-externally-managed',
                              '--record', str(tmp_path / f'{pkg}.txt')],
                             cwd=src / pkg, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stdout + out.stderr
    check_ros2_run_layout(lambda pkg: prefix)
    check_entry_points_import_from_install([prefix], tmp_path)


COLCON = Path(sys.executable).parent / 'colcon'


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    if not COLCON.exists():
        pytest.skip('colcon is not installed in this venv (make setup installs it)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    copy_sources(ws / 'src' / 'rehab')
    out = subprocess.run([str(COLCON), 'build', '--event-handlers', 'console_direct-'],
                         cwd=ws, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    finished = [line.split()[2] for line in out.stdout.splitlines()
                if line.startswith('Finished <<<')]
    assert sorted(finished) == PACKAGES, out.stdout[-2000:]
    # colcon orders the build by the manifests' dependencies
    for pkg in PACKAGES:
        for dep in manifest(pkg).findall('exec_depend'):
            if dep.text in PACKAGES:
                assert finished.index(dep.text) < finished.index(pkg), (dep.text, pkg)
    return ws / 'install'


@pytest.mark.slow
def test_colcon_build_installs_every_package_for_ros2_run(colcon_install):
    check_ros2_run_layout(lambda pkg: colcon_install / pkg)
    prefixes = [colcon_install / pkg for pkg in PACKAGES]
    check_entry_points_import_from_install(prefixes, colcon_install)


@pytest.mark.slow            # a colcon build
def test_colcon_install_setup_sh_puts_every_package_on_the_paths(colcon_install):
    """`. install/setup.sh`, as the docs say: colcon-core writes the POSIX sh script; the
    bash one needs colcon-bash, which make setup does not install."""
    assert (colcon_install / 'setup.sh').is_file()
    assert not (colcon_install / 'setup.bash').exists()     # the docs say why not
    script = ('. ./setup.sh && printf "%s\\n" "$AMENT_PREFIX_PATH" "$PYTHONPATH" && '
              'python3 -c "import rehab_observer, sys; print(rehab_observer.__file__)"')
    env = {k: v for k, v in os.environ.items()
           if k not in ('AMENT_PREFIX_PATH', 'PYTHONPATH', 'COLCON_PREFIX_PATH')}
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env["PATH"]}'
    out = subprocess.run(['sh', '-c', script], cwd=colcon_install, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    ament, python, module = out.stdout.splitlines()[-3:]
    for pkg in PACKAGES:
        assert str(colcon_install / pkg) in ament.split(os.pathsep), pkg
    assert any(p.startswith(str(colcon_install)) for p in python.split(os.pathsep)), python
    assert module.startswith(str(colcon_install)), module     # from the install, not src/


def test_colcon_built_node_starts_as_ros2_run_would_and_joins_the_graph(colcon_install,
                                                                       domain_id):
    """`ros2 run rehab_observer observer`: ament index lookup, then lib/<pkg>/<exe>."""
    from ament_index_python.packages import get_package_prefix
    prefixes = [colcon_install / pkg for pkg in PACKAGES]
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(map(str, prefixes))
    try:
        exe = Path(get_package_prefix('rehab_observer')) / 'lib/rehab_observer/observer'
    finally:
        del os.environ['AMENT_PREFIX_PATH']
    env = dict(graph_env(domain_id), PYTHONPATH=python_path(prefixes))
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'runtime.clock:=wall'], env=env,
                            cwd=colcon_install, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    tester = RosTester(domain_id)
    try:
        joined = tester.spin_until(lambda: 'observer' in tester.node.get_node_names(),
                                   timeout=60)
        assert joined, proc.stdout.read() if proc.poll() is not None else 'not in graph'
    finally:
        tester.close()
        stop(proc)
