"""bench/ scripts re-execute in .venv/ exactly as the user commands do: scripts/_venv.py
(loaded by path, which leaves sys.argv alone, unlike runpy)."""
import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    '_scripts_venv', Path(__file__).resolve().parents[1] / 'scripts' / '_venv.py')
_spec.loader.exec_module(importlib.util.module_from_spec(_spec))
