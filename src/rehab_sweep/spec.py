"""A sweep spec: base configuration, axes, design; and the points it stands for.

A spec is a YAML file (``config/sweeps/*.yaml``)::

    config: [rehab.yaml, scenarios.yaml]   # optional; files of config/, in order
    set:                                   # optional; fixed dotted keys over the files
      run.scenario: circle
    axes:
      run.latency_ms: [0.0, 2.0, 4.0]      # a key and its values
      run.gains: [paper, deployment]
      payload_kg:                          # a named axis that sets keys linearly:
        values: [0.0, 0.5, 1.0]            #   key = offset + scale * value
        set: {scenarios.circle.mass_change_link_mass_kg: {offset: [2.0, 0.85],
                                                          scale: [0.0, 1.0]}}
    seeds: 3                               # plant.seed 0, 1, 2 at every point (or a list)
    design: {kind: grid}                   # grid | random | lhs (with points: N, seed: S)
    maps: {heatmap: [run.latency_ms, payload_kg], line: [run.latency_ms]}

A dotted key names a config key as the files spell it: its first part a node (``plant``,
``observer``, ``controller``...) or else a key of ``/**`` (``run``, ``robot``,
``scenarios``...).  Every point of the design is validated by the config's own schema
(rehab_config.schema.build_config) before any run; an error names the point and the key.
For ``random`` and ``lhs`` an axis may give ``range: [lo, hi]`` (uniform) instead of values;
for ``grid`` a range needs ``levels: n`` (evenly spaced, ends included).
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from rehab_config.errors import ConfigError
from rehab_config.schema import (
    CONFIG_DIR,
    DEFAULT_CONFIG_FILES,
    NODE_NAMES,
    StackConfig,
    build_config,
    load_tree,
    set_in_tree,
)

__all__ = ['SweepSpec', 'Sweep', 'Point', 'load_sweep', 'resolve_key', 'SEED_KEY',
           'DURATION_KEY', 'SETTLE_KEY']

SEED_KEY = 'plant.seed'
DURATION_KEY = 'run.duration_s'
SETTLE_KEY = 'run.settle_s'
SHARED = '/**'


def resolve_key(dotted: str) -> tuple[str, str]:
    """``'plant.seed'`` -> ``('plant', 'seed')``; ``'run.latency_ms'`` -> ``('/**', ...)``."""
    if dotted.startswith(SHARED + '.'):
        return SHARED, dotted[len(SHARED) + 1:]
    head, _, rest = dotted.partition('.')
    if head in NODE_NAMES and rest:
        return head, rest
    return SHARED, dotted


def apply(tree: dict, values: Mapping[str, Any]) -> dict:
    """A copy of ``tree`` with each dotted key set to its value."""
    out = copy.deepcopy(tree)
    for key, value in values.items():
        node, rest = resolve_key(key)
        set_in_tree(out, node, rest, value)
    return out


# ------------------------------------------------------------------ the spec model
class _Model(BaseModel):
    model_config = ConfigDict(strict=True, frozen=True, extra='forbid')


class LinearSet(_Model):
    """key = offset + scale * axis value (a number or a list of numbers each)."""

    offset: float | list[float]
    scale: float | list[float]


class Axis(_Model):
    values: list[Any] | None = None
    range: list[float] | None = Field(default=None, min_length=2, max_length=2)
    levels: int | None = Field(default=None, ge=2)
    set: dict[str, LinearSet] | None = None   # a named axis; None: the name is the key


class Design(_Model):
    kind: str = 'grid'
    points: int | None = Field(default=None, ge=1)
    seed: int = Field(default=0, ge=0)

    @field_validator('kind')
    @classmethod
    def _kind(cls, value: str) -> str:
        if value not in ('grid', 'random', 'lhs'):
            raise ValueError(f"expected one of ['grid', 'random', 'lhs'], got {value!r}")
        return value


class Maps(_Model):
    heatmap: list[str] = []       # two axes
    line: list[str] = []          # axes, one line plot each
    panels: list[str] = []        # axes with one panel per value (else: one figure each)


class SweepSpec(_Model):
    description: str = ''
    config: list[str] = [p.name for p in DEFAULT_CONFIG_FILES]
    set: dict[str, Any] = {}
    axes: dict[str, Axis] = Field(min_length=1)
    seeds: int | list[int] = 1
    design: Design = Design()
    maps: Maps = Maps()

    @field_validator('axes', mode='before')
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        """``key: [v1, v2]`` is ``key: {values: [v1, v2]}``."""
        if isinstance(value, Mapping):
            return {k: {'values': v} if isinstance(v, list) else v for k, v in value.items()}
        return value


def _spec_error(err: ValidationError) -> ConfigError:
    first = err.errors(include_url=False)[0]
    key = '.'.join(str(p) for p in first['loc'])
    problem = {'extra_forbidden': 'unknown key', 'missing': 'missing'}.get(
        first['type'], f"{first['msg']}, got {first['input']!r}")
    return ConfigError(f'sweep spec: {key}: {problem}')


# ------------------------------------------------------------------ points
@dataclass(frozen=True)
class Point:
    """One point of the design: the axes' values and the dotted keys they set."""

    index: int
    params: dict[str, Any]          # axis name -> value (as the spec gives it)
    keys: dict[str, Any]            # dotted config key -> value


@dataclass
class Sweep:
    """A validated spec: the base tree, the points, the seeds."""

    spec: SweepSpec
    text: str                       # the spec as written (for the HTML page)
    base_tree: dict
    points: list[Point]
    seeds: list[int]
    duration_s: float | None        # --duration, if given
    configs: list[StackConfig] = field(repr=False, default_factory=list)  # one per point

    @property
    def axis_names(self) -> list[str]:
        return list(self.spec.axes)

    @property
    def runs(self) -> int:
        return len(self.points) * len(self.seeds)

    def run_index(self, point: int, seed_position: int) -> int:
        return point * len(self.seeds) + seed_position

    @property
    def digest(self) -> str:
        """What makes two sweeps the same (spec and --duration; not --limit)."""
        body = json.dumps({'spec': self.spec.model_dump(mode='json'),
                           'duration_s': self.duration_s}, sort_keys=True)
        return hashlib.sha256(body.encode()).hexdigest()[:16]


def _linear(setter: LinearSet, value: float, where: str) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'sweep spec: {where}: a linear set needs a number, got {value!r}')
    out = np.asarray(setter.offset, dtype=float) + np.asarray(setter.scale, dtype=float) * value
    return out.tolist() if out.ndim else float(out)


def axis_keys(name: str, axis: Axis, value: Any) -> dict[str, Any]:
    """The dotted config keys that value ``value`` of axis ``name`` sets."""
    if axis.set is None:
        return {name: value}
    return {key: _linear(s, value, f'axes.{name}') for key, s in axis.set.items()}


def _grid_values(name: str, axis: Axis) -> list[Any]:
    if axis.values is not None:
        return list(axis.values)
    if axis.range is None or axis.levels is None:
        raise ConfigError(f'sweep spec: axes.{name}: a grid needs values, or range and levels')
    return [float(v) for v in np.linspace(axis.range[0], axis.range[1], axis.levels)]


def design_params(spec: SweepSpec) -> list[dict[str, Any]]:
    """The axis values of every point, in design order (grid: last axis fastest)."""
    names = list(spec.axes)
    for name, axis in spec.axes.items():
        if (axis.values is None) == (axis.range is None):
            raise ConfigError(f'sweep spec: axes.{name}: expected values or range (one)')
        if axis.values is not None and not axis.values:
            raise ConfigError(f'sweep spec: axes.{name}.values: expected at least one value')
    design = spec.design
    if design.kind == 'grid':
        if design.points is not None:
            raise ConfigError('sweep spec: design.points: a grid has all its points '
                              '(use --limit to run fewer)')
        levels = [_grid_values(n, spec.axes[n]) for n in names]
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*levels)]
    if design.points is None:
        raise ConfigError(f'sweep spec: design.points: missing (design {design.kind})')
    rng = np.random.default_rng(design.seed)
    n = design.points
    columns = {}
    for name in names:
        axis = spec.axes[name]
        if design.kind == 'lhs':     # one draw in each of n strata, strata shuffled
            u = (rng.permutation(n) + rng.random(n)) / n
        else:
            u = rng.random(n)
        if axis.values is not None:
            k = len(axis.values)
            columns[name] = [axis.values[min(int(x * k), k - 1)] for x in u]
        else:
            lo, hi = axis.range
            columns[name] = [float(lo + (hi - lo) * x) for x in u]
    return [{name: columns[name][i] for name in names} for i in range(n)]


def _seeds(spec: SweepSpec) -> list[int]:
    if isinstance(spec.seeds, int):
        if spec.seeds < 1:
            raise ConfigError(f'sweep spec: seeds: expected at least 1, got {spec.seeds}')
        return list(range(spec.seeds))
    if not spec.seeds or len(set(spec.seeds)) != len(spec.seeds) or min(spec.seeds) < 0:
        raise ConfigError(f'sweep spec: seeds: expected distinct integers >= 0, '
                          f'got {spec.seeds}')
    return list(spec.seeds)


def _describe(params: Mapping[str, Any]) -> str:
    return ', '.join(f'{k}={v!r}' for k, v in params.items())


def load_sweep(path: str | Path | None = None, *, text: str | None = None,
               duration_s: float | None = None, limit: int | None = None,
               config_files: Sequence[str | Path] = ()) -> Sweep:
    """Read and validate a spec (file or ``text``); every point is checked by the config
    schema.  ``config_files`` (sweep.py --config) go over the spec's config files and
    under its ``set`` and axes.  ``duration_s`` overrides run.duration_s (and, unless
    the spec sets it, run.settle_s becomes simulate.py's default for that duration);
    ``limit`` keeps the first points of the design."""
    from rehab_bringup.cli import default_settle_s
    if text is None:
        text = Path(path).read_text()
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f'sweep spec: not valid YAML: {err}') from None
    if not isinstance(raw, dict):
        raise ConfigError('sweep spec: expected a mapping with axes (and config, set, '
                          'seeds, design, maps)')
    try:
        spec = SweepSpec.model_validate(raw)
    except ValidationError as err:
        raise _spec_error(err) from None
    names = list(spec.axes)
    for name, axis in spec.axes.items():
        touched = list(axis.set) if axis.set is not None else [name]
        if SEED_KEY in touched:
            raise ConfigError(f'sweep spec: axes.{name}: the seeds are `seeds:`, not an axis')
        if duration_s is not None and DURATION_KEY in touched:
            raise ConfigError(f'sweep spec: axes.{name}: --duration fixes {DURATION_KEY}')
    for name in [*spec.maps.heatmap, *spec.maps.line, *spec.maps.panels]:
        if name not in names:
            raise ConfigError(f'sweep spec: maps: {name!r} is not an axis (axes: {names})')
    if spec.maps.heatmap and len(spec.maps.heatmap) != 2:
        raise ConfigError('sweep spec: maps.heatmap: expected two axes')
    seeds = _seeds(spec)
    files = [*(Path(f) if Path(f).is_absolute() else CONFIG_DIR / f for f in spec.config),
             *map(Path, config_files)]
    fixed = dict(spec.set)
    if duration_s is not None:
        fixed[DURATION_KEY] = float(duration_s)
        fixed.setdefault(SETTLE_KEY, default_settle_s(float(duration_s)))
    base_tree = apply(load_tree(files), fixed)
    try:
        build_config(base_tree)
    except ConfigError as err:
        raise ConfigError(f'sweep spec: config and set: {err}') from None
    params = design_params(spec)
    if limit is not None:
        params = params[:limit]
    points, configs = [], []
    for index, values in enumerate(params):
        keys: dict[str, Any] = {}
        for name, value in values.items():
            keys.update(axis_keys(name, spec.axes[name], value))
        try:
            configs.append(build_config(apply(base_tree, keys)))
        except ConfigError as err:
            raise ConfigError(f'sweep spec: point {index} ({_describe(values)}): {err}'
                              ) from None
        points.append(Point(index, values, keys))
    return Sweep(spec=spec, text=text, base_tree=base_tree, points=points, seeds=seeds,
                 duration_s=duration_s, configs=configs)


def merge_point(base_tree: dict, keys: Mapping[str, Any]) -> StackConfig:
    """The config of one point (what the workers build from the base tree)."""
    return build_config(apply(base_tree, keys))


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
        float(value))


