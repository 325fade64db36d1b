"""The control laws a run can name: one entry per law in the config's ``laws`` table.

``run.mode`` is a key of the ``/**`` section's ``laws`` table, whose value names the
law's class as ``package.module:Class`` (config/rehab.yaml has the paper's three).  The
class, a :class:`rehab_controller.laws.ControlLaw`, declares everything else once: its
label and plot style, what it reads (``uses_force``, ``uses_velocity_estimate``), the
model of its gains (``controller.gains.<profile>.<mode>``) and its tick (``step``, for
one run and for a batch).  So a law is added by its module, its config entry and its
gains; nothing else reads the mode string (docs/guides/adding-a-law.md).

A config file can add a law of a module outside ``src/``: the module must be importable
by every process that loads the config (the node processes too: put its folder on
``PYTHONPATH``).  Pure Python, no rclpy: the analysis reads the labels and styles here.
"""
from __future__ import annotations

import functools

from rehab_config.errors import ConfigError
from rehab_config.laws import SEEN, LawSpec, law_spec, law_specs
from rehab_config.schema import DEFAULT_CONFIG_FILES, SHARED, load_tree

__all__ = ['LawSpec', 'law_spec', 'law_specs', 'law_label', 'law_style', 'known_laws',
           'default_modes', 'lookup', 'find']

@functools.cache
def _default_table() -> dict[str, str]:
    return dict(load_tree(DEFAULT_CONFIG_FILES).get(SHARED, {}).get('laws', {}))


def default_modes() -> tuple[str, ...]:
    """The modes of the default config files' ``laws`` table, in its order (as
    ``rehab_config.schema.MODES``)."""
    return tuple(_default_table())


def known_laws() -> dict[str, LawSpec]:
    """The laws of the default config files, then any other resolved in this process."""
    return {**law_specs(_default_table()), **SEEN}


def find(mode: str) -> LawSpec | None:
    """Law ``mode`` if a config of this process or the default files has it, else None."""
    spec = SEEN.get(mode)
    if spec is None and mode in _default_table():
        spec = law_spec(mode, _default_table())
    return spec


def lookup(mode: str) -> LawSpec:
    """Law ``mode`` by its name alone: one of a config loaded in this process, else of
    the default files (ConfigError if neither has it)."""
    spec = find(mode)
    if spec is None:
        raise ConfigError(f'mode: expected one of {list(known_laws())}, got {mode!r}')
    return spec


def law_label(mode: str) -> str:
    """The label of law ``mode`` for legends and tables (the mode itself if unknown)."""
    spec = find(mode)
    return mode if spec is None else spec.label


def law_style(mode: str) -> tuple:
    """(colour, line style) of law ``mode`` (None, '-' if unknown)."""
    spec = find(mode)
    return (None, '-') if spec is None else spec.style
