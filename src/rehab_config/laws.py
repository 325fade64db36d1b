"""A law's entry in the config's ``laws`` table: ``<mode>: package.module:Class``.

The class is imported by name (importlib): so a config can name a law of any package,
one outside ``src/`` too, without this package importing it.  The name-based look-ups
(labels, styles) are :mod:`rehab_config.registry`.
"""
from __future__ import annotations

import functools
import importlib
from collections.abc import Mapping
from typing import NamedTuple

from rehab_config.errors import ConfigError

__all__ = ['LawSpec', 'law_class', 'law_spec', 'law_specs', 'SEEN']

# every law resolved in this process (mode -> spec): the labels of results read later
SEEN: dict[str, LawSpec] = {}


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
        """``cls.batched`` (B runs as one law), or None when the class has no batch step
        (no ``batched``, or no ``step`` of its own, ControlLaw.step being abstract): the
        batch refuses this law."""
        step = getattr(self.cls, 'step', None)
        if step is None or getattr(step, '__isabstractmethod__', False):
            return None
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
    SEEN[mode] = spec
    return spec


def law_specs(laws: Mapping[str, str]) -> dict[str, LawSpec]:
    """Every law of the table, by mode, in its order."""
    return {mode: law_spec(mode, laws) for mode in laws}


