"""Typed, validated view of the ROS 2 parameter files in ``config/``.

The files are ordinary ROS 2 parameter files (``node: ros__parameters: {...}``,
``/**`` for every node).  The offline simulator reads them with :func:`load_tree`;
a node receives the same values from rclpy and rebuilds the nested dict with
:func:`unflatten`.  Both then go through the same parsers below, so a bad value is
rejected the same way everywhere, with a :class:`ConfigError` naming the key.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rehab_msgs_py.errors import ConfigError

__all__ = [
    'CONFIG_DIR', 'DEFAULT_CONFIG_FILES', 'MODES', 'NODE_NAMES',
    'RobotParams', 'UserForceParams', 'PlantParams', 'ObserverParams', 'GainSet',
    'NNParams', 'NETWORK_CENTERS', 'RobustParams', 'SafetyParams', 'ControllerParams', 'Scenario',
    'RunParams', 'StackConfig',
    'load_tree', 'merge_trees', 'unflatten', 'flatten', 'node_view', 'build_config',
    'load_config', 'set_in_tree', 'dump_tree',
]



def _find_config_dir() -> Path:
    """config/ of the source tree, else share/rehab_config/config of an install prefix.

    A source checkout (or editable install) has ``<repo>/config``; ``colcon build`` or
    ``setup.py install --prefix P`` puts the files into ``P/share/rehab_config/config``,
    and this module into ``P/lib/python3.X/site-packages/rehab_config``.
    """
    here = Path(__file__).resolve()
    for parent in here.parents:
        for candidate in (parent / 'config', parent / 'share' / 'rehab_config' / 'config'):
            if (candidate / 'rehab.yaml').is_file():
                return candidate
    return here.parents[2] / 'config'  # the source layout, named in the error if absent


CONFIG_DIR = _find_config_dir()
DEFAULT_CONFIG_FILES = (CONFIG_DIR / 'rehab.yaml', CONFIG_DIR / 'scenarios.yaml')
MODES = ('model_based', 'state_feedback', 'output_feedback')
NODE_NAMES = ('plant', 'reference', 'observer', 'controller', 'recorder', 'live')
SHARED = '/**'
# Parameters rclpy declares on every node by itself.
_ROS_BUILTIN_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


# --------------------------------------------------------------------------- values
@dataclass(frozen=True)
class RobotParams:
    """Two-link arm of Table 1.  All arrays are (2,), joint order."""

    link_mass_kg: np.ndarray
    link_length_m: np.ndarray
    com_fraction: np.ndarray
    inertia_coefficient: np.ndarray
    gravity_mps2: float

    @property
    def com_length_m(self) -> np.ndarray:
        """l_ci, distance from joint i to the centre of mass of link i [m]."""
        return self.com_fraction * self.link_length_m

    @property
    def inertia_kgm2(self) -> np.ndarray:
        """I_i about the centre of mass [kg m^2]."""
        return self.inertia_coefficient * self.link_mass_kg * self.link_length_m ** 2

    def with_masses(self, link_mass_kg: np.ndarray) -> RobotParams:
        return replace(self, link_mass_kg=np.asarray(link_mass_kg, dtype=float))


@dataclass(frozen=True)
class UserForceParams:
    """f(t) = bias + sin_amp sin(w t) + cos_amp cos(w t) + d(t), d ~ N(0, std^2) [N]."""

    bias_n: np.ndarray
    sin_amplitude_n: np.ndarray
    cos_amplitude_n: np.ndarray
    frequency_radps: float
    noise_std_n: float


@dataclass(frozen=True)
class PlantParams:
    initial_position_rad: np.ndarray
    initial_velocity_radps: np.ndarray
    user_force: UserForceParams
    position_noise_std_rad: float
    seed: int
    integrator_substeps: int


@dataclass(frozen=True)
class ObserverParams:
    epsilon: float
    lambda1: np.ndarray
    discretization: str


@dataclass(frozen=True)
class GainSet:
    """Diagonals of K1 and K2, each (2,)."""

    k1: np.ndarray
    k2: np.ndarray


NETWORK_CENTERS = ('corners', 'grid')


@dataclass(frozen=True)
class NNParams:
    """One RBF network profile (controller.nn.<name>).

    S_k(Z) = exp(-||Z / input_scale - mu_k||^2 / eta_squared), mu_k either the 2^8
    corners of {-c, c}^8 (``centers: corners``, c = center_magnitude) or a grid with
    ``grid_levels[j]`` points spread evenly over [-grid_half_width[j], grid_half_width[j]]
    in coordinate j (``centers: grid``).  The weights are bounded by sigma-modification
    and, when ``weight_bound`` is finite, by projection onto ||W_i|| <= weight_bound.
    """

    centers: str
    center_magnitude: float          # corners only
    grid_levels: tuple[int, ...]     # grid only, (8,)
    grid_half_width: np.ndarray      # grid only, (8,)
    input_scale: np.ndarray          # (8,) Z_j is divided by input_scale[j]
    eta_squared: float
    sigma: np.ndarray
    gamma: np.ndarray
    weight_bound: float              # inf: no projection

    @property
    def structure(self) -> tuple:
        """What fixes the basis functions (not the adaptation): equal means same S(Z)."""
        return (self.centers, self.center_magnitude, self.grid_levels,
                tuple(self.grid_half_width.tolist()), tuple(self.input_scale.tolist()),
                self.eta_squared)


@dataclass(frozen=True)
class RobustParams:
    term: str
    sign: str
    boundary_layer_width: float
    force_bound_n: np.ndarray


@dataclass(frozen=True)
class SafetyParams:
    """Limits enforced around the laws, by the controller and by the plant/driver side.

    None of them can be changed at runtime (the nodes refuse such parameter changes).
    """

    torque_limit_nm: np.ndarray          # (2,) |tau_i| is clipped here, on both sides
    position_limit_rad: np.ndarray       # (2,) |q_i| beyond it: safe stop (latched)
    velocity_limit_radps: np.ndarray     # (2,) |v_i| beyond it: safe stop (latched)
    measurement_timeout_ticks: int       # controller: no fresh sample for N ticks -> 0 Nm
    command_timeout_ticks: int           # plant/driver: no fresh command for N ticks -> 0 Nm


@dataclass(frozen=True)
class ControllerParams:
    nn: NNParams                     # the profile run.network selects
    networks: dict[str, NNParams]    # every profile of controller.nn
    robust: RobustParams
    gains: dict[str, dict[str, GainSet]]
    model_based_knows_mass_change: bool

    def gain_set(self, profile: str, mode: str) -> GainSet:
        return self.gains[profile][mode]


@dataclass(frozen=True)
class Scenario:
    name: str
    reference: str
    amplitude_rad: np.ndarray
    frequency_radps: float
    phase_rad: np.ndarray
    offset_rad: np.ndarray
    mass_change_time_s: float
    mass_change_link_mass_kg: np.ndarray

    @property
    def has_mass_change(self) -> bool:
        return self.mass_change_time_s >= 0.0


@dataclass(frozen=True)
class RunParams:
    mode: str
    scenario: str
    gains: str
    network: str
    duration_s: float
    settle_s: float
    latency_ms: float
    stability_error_bound_rad: float


@dataclass(frozen=True)
class StackConfig:
    """Everything one run needs; built from the parameter files."""

    robot: RobotParams
    rate_hz: float
    run: RunParams
    scenarios: dict[str, Scenario]
    plant: PlantParams
    observer: ObserverParams
    controller: ControllerParams
    safety: SafetyParams
    tree: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def scenario(self) -> Scenario:
        return self.scenarios[self.run.scenario]

    @property
    def gain_set(self) -> GainSet:
        return self.controller.gain_set(self.run.gains, self.run.mode)

    @property
    def ticks(self) -> int:
        return int(round(self.run.duration_s * self.rate_hz))


# ------------------------------------------------------------------------ the reader
class _Section:
    """Reads typed values out of one mapping and remembers which keys were used."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, Mapping):
            raise ConfigError(f'{path}: expected a mapping, got {data!r}')
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f'{self.path}.{key}' if self.path else key

    def _get(self, key: str) -> Any:
        if key not in self.data:
            raise ConfigError(f'{self._key(key)}: missing')
        self.used.add(key)
        return self.data[key]

    def number(self, key: str, *, minimum: float | None = None, positive: bool = False,
               allow_inf: bool = False) -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{self._key(key)}: expected a number, got {value!r}')
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise ConfigError(f'{self._key(key)}: expected a finite number, got {value}')
        if positive and not value > 0.0:
            raise ConfigError(f'{self._key(key)}: expected a positive number, got {value}')
        if minimum is not None and value < minimum:
            raise ConfigError(f'{self._key(key)}: expected a number >= {minimum}, got {value}')
        return value

    def integer(self, key: str, *, minimum: int | None = None) -> int:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f'{self._key(key)}: expected an integer, got {value!r}')
        if minimum is not None and value < minimum:
            raise ConfigError(f'{self._key(key)}: expected an integer >= {minimum}, got {value}')
        return value

    def boolean(self, key: str) -> bool:
        value = self._get(key)
        if not isinstance(value, bool):
            raise ConfigError(f'{self._key(key)}: expected true or false, got {value!r}')
        return value

    def vector(self, key: str, length: int = 2, *, positive: bool = False,
               minimum: float | None = None) -> np.ndarray:
        value = self._get(key)
        if (not isinstance(value, (list, tuple)) or len(value) != length
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ConfigError(f'{self._key(key)}: expected a list of {length} numbers, '
                              f'got {value!r}')
        array = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(array)):
            raise ConfigError(f'{self._key(key)}: expected finite numbers, got {value!r}')
        if positive and not np.all(array > 0.0):
            raise ConfigError(f'{self._key(key)}: expected positive numbers, got {value!r}')
        if minimum is not None and not np.all(array >= minimum):
            raise ConfigError(f'{self._key(key)}: expected numbers >= {minimum}, '
                              f'got {value!r}')
        array.setflags(write=False)
        return array

    def choice(self, key: str, options: Iterable[str]) -> str:
        options = tuple(options)
        value = self._get(key)
        if value not in options:
            raise ConfigError(f'{self._key(key)}: expected one of {list(options)}, got {value!r}')
        return value

    def sub(self, key: str) -> _Section:
        return _Section(self._get(key), self._key(key))

    def has(self, key: str) -> bool:
        return key in self.data

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ConfigError(f'{self._key(unknown[0])}: unknown key '
                              f'(known keys: {sorted(self.used)})')


# ------------------------------------------------------------------------ the parsers
def _parse_robot(s: _Section) -> RobotParams:
    robot = RobotParams(
        link_mass_kg=s.vector('link_mass_kg', positive=True),
        link_length_m=s.vector('link_length_m', positive=True),
        com_fraction=s.vector('com_fraction', positive=True),
        inertia_coefficient=s.vector('inertia_coefficient', minimum=0.0),
        gravity_mps2=s.number('gravity_mps2', minimum=0.0),
    )
    s.finish()
    return robot


def _parse_run(s: _Section) -> RunParams:
    run = RunParams(
        mode=s.choice('mode', MODES),
        scenario=str(s._get('scenario')),
        gains=str(s._get('gains')),
        network=str(s._get('network')),
        duration_s=s.number('duration_s', positive=True),
        settle_s=s.number('settle_s', minimum=0.0),
        latency_ms=s.number('latency_ms', minimum=0.0),
        stability_error_bound_rad=s.number('stability_error_bound_rad', positive=True),
    )
    s.finish()
    return run


def _parse_scenario(name: str, s: _Section) -> Scenario:
    scenario = Scenario(
        name=name,
        reference=s.choice('reference', ('circle', 'step')),
        amplitude_rad=s.vector('amplitude_rad'),
        frequency_radps=s.number('frequency_radps', minimum=0.0),
        phase_rad=s.vector('phase_rad'),
        offset_rad=s.vector('offset_rad'),
        mass_change_time_s=s.number('mass_change_time_s'),
        mass_change_link_mass_kg=s.vector('mass_change_link_mass_kg', positive=True),
    )
    s.finish()
    return scenario


def _parse_scenarios(s: _Section) -> dict[str, Scenario]:
    scenarios = {name: _parse_scenario(name, s.sub(name)) for name in list(s.data)}
    if not scenarios:
        raise ConfigError(f'{s.path}: expected at least one scenario')
    return scenarios


def _parse_plant(s: _Section) -> PlantParams:
    f = s.sub('user_force')
    user_force = UserForceParams(
        bias_n=f.vector('bias_n'),
        sin_amplitude_n=f.vector('sin_amplitude_n'),
        cos_amplitude_n=f.vector('cos_amplitude_n'),
        frequency_radps=f.number('frequency_radps', minimum=0.0),
        noise_std_n=f.number('noise_std_n', minimum=0.0),
    )
    f.finish()
    plant = PlantParams(
        initial_position_rad=s.vector('initial_position_rad'),
        initial_velocity_radps=s.vector('initial_velocity_radps'),
        user_force=user_force,
        position_noise_std_rad=s.number('position_noise_std_rad', minimum=0.0),
        seed=s.integer('seed', minimum=0),
        integrator_substeps=s.integer('integrator_substeps', minimum=1),
    )
    s.finish()
    return plant


def _parse_observer(s: _Section) -> ObserverParams:
    observer = ObserverParams(
        epsilon=s.number('epsilon', positive=True),
        lambda1=s.vector('lambda1', positive=True),
        discretization=s.choice('discretization',
                                ('zoh_newest', 'zoh_previous', 'foh', 'euler')),
    )
    s.finish()
    return observer


def _parse_gain_set(s: _Section) -> GainSet:
    gains = GainSet(k1=s.vector('k1', positive=True), k2=s.vector('k2', positive=True))
    s.finish()
    return gains


def _parse_safety(s: _Section) -> SafetyParams:
    safety = SafetyParams(
        torque_limit_nm=s.vector('torque_limit_nm', positive=True),
        position_limit_rad=s.vector('position_limit_rad', positive=True),
        velocity_limit_radps=s.vector('velocity_limit_radps', positive=True),
        measurement_timeout_ticks=s.integer('measurement_timeout_ticks', minimum=1),
        command_timeout_ticks=s.integer('command_timeout_ticks', minimum=1),
    )
    s.finish()
    return safety


def _parse_network(s: _Section) -> NNParams:
    centers = s.choice('centers', NETWORK_CENTERS)
    magnitude, levels, half_width = math.nan, (), np.zeros(8)
    if centers == 'corners':
        magnitude = s.number('center_magnitude', positive=True)
    else:
        raw = s._get('grid_levels')
        if (not isinstance(raw, (list, tuple)) or len(raw) != 8
                or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in raw)):
            raise ConfigError(f'{s._key("grid_levels")}: expected a list of 8 integers >= 1, '
                              f'got {raw!r}')
        levels = tuple(int(v) for v in raw)
        half_width = s.vector('grid_half_width', 8, minimum=0.0)
    nn = NNParams(
        centers=centers, center_magnitude=magnitude, grid_levels=levels,
        grid_half_width=half_width,
        input_scale=s.vector('input_scale', 8, positive=True),
        eta_squared=s.number('eta_squared', positive=True),
        sigma=s.vector('sigma', positive=True),
        gamma=s.vector('gamma', positive=True),
        weight_bound=s.number('weight_bound', positive=True, allow_inf=True),
    )
    s.finish()
    return nn


def _parse_controller(s: _Section, network: str) -> ControllerParams:
    nn_s = s.sub('nn')
    networks = {name: _parse_network(nn_s.sub(name)) for name in list(nn_s.data)}
    nn_s.finish()
    if network not in networks:
        raise ConfigError(f'run.network: expected one of {sorted(networks)}, got {network!r}')
    r = s.sub('robust')
    robust = RobustParams(
        term=r.choice('term', ('paper', 'bounded', 'none')),
        sign=r.choice('sign', ('sign', 'boundary_layer')),
        boundary_layer_width=r.number('boundary_layer_width', positive=True),
        force_bound_n=r.vector('force_bound_n', minimum=0.0),
    )
    r.finish()
    g = s.sub('gains')
    gains: dict[str, dict[str, GainSet]] = {}
    for profile in list(g.data):
        p = g.sub(profile)
        gains[profile] = {mode: _parse_gain_set(p.sub(mode)) for mode in MODES}
        p.finish()
    g.finish()
    controller = ControllerParams(
        nn=networks[network], networks=networks, robust=robust, gains=gains,
        model_based_knows_mass_change=s.boolean('model_based_knows_mass_change'),
    )
    s.finish()
    return controller


# ------------------------------------------------------------------------ file level
def load_tree(paths: Iterable[str | Path]) -> dict:
    """Read ROS 2 parameter files and merge them in order (later files win)."""
    tree: dict = {}
    for path in paths:
        path = Path(path)
        try:
            with path.open() as stream:
                data = yaml.safe_load(stream)
        except OSError as err:
            raise ConfigError(f'could not read parameter file {path}: {err.strerror}') from None
        except yaml.YAMLError as err:
            raise ConfigError(f'{path}: not valid YAML: {err}') from None
        if data is None:
            continue
        if not isinstance(data, dict):
            raise ConfigError(f'{path}: expected `node_name: ros__parameters: ...` mappings')
        for node, body in data.items():
            if not isinstance(body, dict) or set(body) != {'ros__parameters'}:
                raise ConfigError(f'{path}: {node}: expected exactly one key '
                                  f'`ros__parameters`, got {body!r:.80}')
            tree = merge_trees(tree, {node: body['ros__parameters'] or {}})
    return tree


def merge_trees(base: dict, override: Mapping) -> dict:
    """Deep-merge ``override`` into a copy of ``base``."""
    merged = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
            merged[key] = merge_trees(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def set_in_tree(tree: dict, node: str, dotted_key: str, value: Any) -> None:
    """Set ``tree[node][a][b]... = value`` for ``dotted_key = 'a.b...'`` in place."""
    section = tree.setdefault(node, {})
    *parents, last = dotted_key.split('.')
    for part in parents:
        section = section.setdefault(part, {})
    section[last] = value


def unflatten(flat: Mapping[str, Any]) -> dict:
    """``{'a.b': 1}`` -> ``{'a': {'b': 1}}``: rclpy's parameter names back to a tree."""
    nested: dict = {}
    for name, value in flat.items():
        if isinstance(value, tuple):
            value = list(value)
        *parents, last = name.split('.')
        section = nested
        for part in parents:
            section = section.setdefault(part, {})
        section[last] = value
    return nested


def flatten(nested: Mapping, prefix: str = '') -> dict[str, Any]:
    """Inverse of :func:`unflatten`."""
    flat: dict[str, Any] = {}
    for key, value in nested.items():
        name = f'{prefix}.{key}' if prefix else str(key)
        if isinstance(value, Mapping):
            flat.update(flatten(value, name))
        else:
            flat[name] = value
    return flat


def node_view(tree: Mapping, node: str) -> dict:
    """The parameters a node named ``node`` receives: ``/**`` merged with its own."""
    return merge_trees(dict(tree.get(SHARED, {})), tree.get(node, {}))


def _parse_shared(s: _Section):
    robot = _parse_robot(s.sub('robot'))
    loop = s.sub('loop')
    rate_hz = loop.number('rate_hz', positive=True)
    loop.finish()
    run = _parse_run(s.sub('run'))
    safety = _parse_safety(s.sub('safety'))
    scenarios = _parse_scenarios(s.sub('scenarios'))
    if run.scenario not in scenarios:
        raise ConfigError(f'run.scenario: expected one of {sorted(scenarios)}, '
                          f'got {run.scenario!r}')
    if run.settle_s >= run.duration_s:
        raise ConfigError(f'run.settle_s: expected less than run.duration_s '
                          f'({run.duration_s}), got {run.settle_s}')
    return robot, rate_hz, run, scenarios, safety


_SHARED_KEYS = ('robot', 'loop', 'run', 'safety', 'scenarios')


def build_config(tree: Mapping) -> StackConfig:
    """Validate a whole parameter tree (as :func:`load_tree` returns it)."""
    unknown = sorted(set(tree) - {SHARED, *NODE_NAMES})
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown node name (known: {[SHARED, *NODE_NAMES]})')
    shared = _Section(tree.get(SHARED, {}), '')
    robot, rate_hz, run, scenarios, safety = _parse_shared(shared)
    shared.finish()

    def section(node: str) -> _Section:
        return _Section(tree.get(node, {}), node)

    plant = _parse_plant(section('plant'))
    observer = _parse_observer(section('observer'))
    controller = _parse_controller(section('controller'), run.network)
    if run.gains not in controller.gains:
        raise ConfigError(f'run.gains: expected one of {sorted(controller.gains)}, '
                          f'got {run.gains!r}')
    return StackConfig(robot=robot, rate_hz=rate_hz, run=run, scenarios=scenarios,
                       plant=plant, observer=observer, controller=controller, safety=safety,
                       tree=copy.deepcopy(dict(tree)))


def load_config(paths: Iterable[str | Path] = DEFAULT_CONFIG_FILES,
                overrides: Mapping | None = None) -> StackConfig:
    """Load, merge (files in order, then ``overrides``) and validate."""
    tree = load_tree(paths)
    if overrides:
        tree = merge_trees(tree, overrides)
    return build_config(tree)


def config_from_node_parameters(node: str, flat_parameters: Mapping[str, Any]) -> StackConfig:
    """Rebuild and validate the config from the parameters rclpy gave node ``node``.

    A node only receives ``/**`` and its own section, so the sections of the other
    nodes are taken from the default files; the node's own values win.
    """
    nested = unflatten({k: v for k, v in flat_parameters.items()
                        if k not in _ROS_BUILTIN_PARAMETERS})
    shared = {k: nested.pop(k) for k in _SHARED_KEYS if k in nested}
    tree = load_tree(DEFAULT_CONFIG_FILES)
    tree[SHARED] = merge_trees(tree.get(SHARED, {}), shared)
    tree[node] = merge_trees(tree.get(node, {}), nested) if node in tree else nested
    return build_config(tree)


def dump_tree(tree: Mapping, path: str | Path) -> Path:
    """Write a parameter tree back as a ROS 2 parameter file."""
    path = Path(path)
    body = {node: {'ros__parameters': _plain(section)} for node, section in tree.items()}
    path.write_text(yaml.safe_dump(body, sort_keys=False, default_flow_style=None))
    return path


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
