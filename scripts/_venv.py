"""Let ``python scripts/NAME.py ...`` work from a fresh shell, without the venv activated.

Imported first by every script.  When this interpreter cannot import the project and
``.venv/`` exists, it re-executes the script with ``.venv/bin/python`` (same arguments);
without ``.venv/`` it says in one line what to run.  The re-exec drops the guard
variable of the ``ros_wheels_bootstrapper`` .pth hook, so the venv's interpreter sets
its own LD_LIBRARY_PATH (a guard inherited from another ROS venv would skip that and
rclpy would not load).
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / '.venv' / 'bin' / 'python'
BOOTSTRAP_GUARD = '_ROS_WHEELS_BOOTSTRAP_COMPLETE'
REEXEC_GUARD = '_REHAB_VENV_REEXEC'  # never loop if the venv itself is broken


def ensure_project_importable() -> None:
    if importlib.util.find_spec('rehab_msgs_py') is not None:
        return
    script = Path(sys.argv[0]).name
    if VENV_PYTHON.exists() and not os.environ.get(REEXEC_GUARD):
        env = {k: v for k, v in os.environ.items() if k != BOOTSTRAP_GUARD}
        env[REEXEC_GUARD] = '1'
        os.execve(str(VENV_PYTHON), [str(VENV_PYTHON), *sys.argv], env)
    hint = ('run `make setup` first, then ' if not VENV_PYTHON.exists()
            else 'the venv looks broken: run `make clean setup`, then ')
    sys.exit(f'error: the rehab packages are not importable by {sys.executable}; {hint}'
             f'`source .venv/bin/activate && python scripts/{script} ...`')


ensure_project_importable()
