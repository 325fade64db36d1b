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
import importlib
from collections.abc import Mapping
from typing import NamedTuple

from rehab_config.errors import ConfigError

__all__ = ['LawSpec', 'law_class', 'law_spec', 'law_specs', 'law_label', 'law_style',
           'known_laws', 'default_modes', 'lookup', 'find']

# every law resolved in this process (mode -> spec): the labels of results read later
_SEEN: dict[str, LawSpec] = {}


class LawSpec(NamedTuple):
    """A registered law: its ``mode`` (the key of ``laws``), ``path`` (the entry's
    ``package.module:Class``) and the class it names."""

    mode: str
    path: str
    cls: type

    @property
    def label(self) -> str:
        return self.cls.label or self.mode

    @property
    def style(self) -> tuple:
        """(colour, matplotlib line style) of its curves."""
        return self.cls.style

    @property
    def uses_force(self) -> bool:
        return self.cls.uses_force

    @property
    def uses_velocity_estimate(self) -> bool:
        """It reads the observer's estimate: the graph runs the observer for it."""
        return self.cls.uses_velocity_estimate

    @property
    def adapts(self) -> bool:
        """It learns: its weight_norm and nn_torque_nm logs are its own (else zeros)."""
        return getattr(self.cls, 'adapts', False)

    @property
    def gains_model(self) -> type:
        return self.cls.Gains

    @property
    def batch_step(self):
        """``cls.batched`` (B runs as one law), or None: the batch refuses this law."""
        return getattr(self.cls, 'batched', None)


@functools.cache
def law_class(path: str) -> type:
    """The class ``package.module:Class`` names (imported once per process)."""
    module_name, _, name = path.partition(':')
    if not module_name or not name:
        raise ConfigError(f'expected package.module:Class, got {path!r}')
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(f'{path!r}: cannot import {module_name} ({err}); is its folder '
                          f'on PYTHONPATH?') from None
    cls = getattr(module, name, None)
    if not isinstance(cls, type) or not callable(getattr(cls, 'from_config', None)) \
            or not callable(getattr(cls, 'update', None)):
        raise ConfigError(f'{path!r}: expected a law class (rehab_controller.laws.ControlLaw, '
                          f'with from_config and update), got {cls!r}')
    return cls


def law_spec(mode: str, laws: Mapping[str, str]) -> LawSpec:
    """The law ``mode`` of the table ``laws`` (mode -> package.module:Class)."""
    if mode not in laws:
        raise ConfigError(f'run.mode: expected one of {sorted(laws)} (the laws table), '
                          f'got {mode!r}')
    try:
        spec = LawSpec(mode, laws[mode], law_class(laws[mode]))
    except ConfigError as err:
        raise ConfigError(f'laws.{mode}: {err}') from None
    _SEEN[mode] = spec
    return spec


def law_specs(laws: Mapping[str, str]) -> dict[str, LawSpec]:
    """Every law of the table, by mode, in its order."""
    return {mode: law_spec(mode, laws) for mode in laws}


@functools.cache
def _default_table() -> dict[str, str]:
    from rehab_config.schema import DEFAULT_CONFIG_FILES, SHARED, load_tree
    return dict(load_tree(DEFAULT_CONFIG_FILES).get(SHARED, {}).get('laws', {}))


def default_modes() -> tuple[str, ...]:
    """The modes of the default config files' ``laws`` table, in its order."""
    return tuple(_default_table())


def known_laws() -> dict[str, LawSpec]:
    """The laws of the default config files, then any other resolved in this process."""
    return {**law_specs(_default_table()), **_SEEN}


def find(mode: str) -> LawSpec | None:
    """Law ``mode`` if a config of this process or the default files has it, else None."""
    spec = _SEEN.get(mode)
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
