"""Typed, validated view of the ROS 2 parameter files in ``config/``.

The files are ordinary ROS 2 parameter files (``node: ros__parameters: {...}``,
``/**`` for every node).  The offline simulator reads them with :func:`load_tree`;
a node receives the same values from rclpy and rebuilds the nested dict with
:func:`unflatten`.  Both then go through the same pydantic models below (strict,
frozen, unknown keys rejected), so a bad value is rejected the same way everywhere,
with a :class:`ConfigError` ``key.path: expected ..., got ...``.  The process options
(``-p runtime.<key>:=...``) have their own model, :class:`RuntimeParams`.
"""
from __future__ import annotations

import copy
import difflib
import math
import re
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from rehab_config.errors import ConfigError
from rehab_config.laws import law_spec, law_specs

__all__ = [
    'CONFIG_DIR', 'DEFAULT_CONFIG_FILES', 'FASTDDS_PROFILE_FILE', 'NODE_NAMES',
    'ConfigSection', 'Pair', 'PositivePair', 'NonNegativePair', 'RobotParams',
    'UserForceParams', 'PlantParams', 'ObserverParams', 'GainSet',
    'NNParams', 'NETWORK_CENTERS', 'RobustParams', 'StopParams', 'SafetyParams',
    'EndStopParams', 'MujocoEffects', 'MujocoParams', 'CanopenParams',
    'ControllerParams',
    'Scenario',
    'RunParams', 'StackConfig', 'RuntimeParams',
    'load_tree', 'merge_trees', 'unflatten', 'flatten', 'node_view', 'build_config',
    'load_config', 'config_from_node_parameters', 'runtime_params', 'set_in_tree',
    'dump_tree',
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
# Fast DDS writer defaults (heartbeat period); rehab_node_base.process.run_nodes uses it
FASTDDS_PROFILE_FILE = CONFIG_DIR / 'fastdds.xml'
NODE_NAMES = ('plant', 'reference', 'observer', 'controller', 'recorder', 'live')
SHARED = '/**'
RUNTIME_PREFIX = 'runtime.'


def __getattr__(name: str) -> Any:
    # MODES: the laws of the default files' `laws` table (rehab_config.registry),
    # read when first asked for, not at import
    if name == 'MODES':
        return tuple(load_tree(DEFAULT_CONFIG_FILES).get(SHARED, {}).get('laws', {}))
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


# Parameters rclpy declares on every node by itself.
_ROS_BUILTIN_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


# ------------------------------------------------------------ value types
def _fail(expected: str, value: Any) -> PydanticCustomError:
    return PydanticCustomError('config', 'expected {expected}, got {got}',
                               {'expected': expected, 'got': value})


def _fail_at(key: str, problem: str) -> PydanticCustomError:
    """An error of the sub-key ``key`` found by a model-level check."""
    return PydanticCustomError('config_key', '{key}: {problem}', {'key': key, 'problem': problem})


def Number(*, positive: bool = False, minimum: float | None = None,
           allow_inf: bool = False) -> Any:
    """A finite float (strict: an int is accepted, a bool is not); +inf too with
    ``allow_inf`` (with ``positive``, NaN still fails the bound)."""
    return Annotated[float, Field(gt=0.0 if positive else None, ge=minimum,
                                  allow_inf_nan=allow_inf)]


def Integer(*, minimum: int) -> Any:
    return Annotated[int, Field(ge=minimum)]


def Vector(*, positive: bool = False, minimum: float | None = None, length: int = 2) -> Any:
    """A read-only (length,) float64 array given as a list of numbers."""
    def check(value: Any) -> np.ndarray:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if (not isinstance(value, (list, tuple)) or len(value) != length
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise _fail(f'a list of {length} numbers', repr(value))
        array = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(array)):
            raise _fail('finite numbers', repr(value))
        if positive and not np.all(array > 0.0):
            raise _fail('positive numbers', repr(value))
        if minimum is not None and not np.all(array >= minimum):
            raise _fail(f'numbers >= {minimum}', repr(value))
        array.setflags(write=False)
        return array
    return Annotated[np.ndarray, PlainValidator(check)]


def Choice(*options: str) -> Any:
    return Literal[options]


def _check_stop_category(value: Any) -> int:
    """IEC 60204-1 stop category: 0 or 1 only.  Category 2 (brake, then keep power on
    to hold) is not a category of its own here: it is category 1 with
    ``after_stop: hold``, the default.  A 2 or 3 would silently behave as 1, so it is
    refused by name."""
    if isinstance(value, bool) or value not in (0, 1):
        raise _fail('0 (cut the torque) or 1 (controlled stop; category 2, holding with '
                    'power, is 1 with after_stop: hold)', repr(value))
    return int(value)


def _check_grid_levels(value: Any) -> tuple[int, ...]:
    if (not isinstance(value, (list, tuple)) or len(value) != 8
            or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value)):
        raise _fail('a list of 8 integers >= 1', repr(value))
    return tuple(value)


def _raise(error: Exception) -> Any:
    raise error


def _check_joint_names(value: Any) -> tuple[str, str]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, str) and v.strip() for v in value)
            or len(set(value)) != 2):
        raise _fail('2 distinct, non-empty names', repr(value))
    return tuple(value)


GridLevels = Annotated[tuple[int, ...], PlainValidator(_check_grid_levels)]
JointNames = Annotated[tuple[str, str], PlainValidator(_check_joint_names)]
Flag = bool                     # strict: true or false, never 1 or 'yes'
# '-p runtime.rt_cpus:=1' arrives as an int, '0,1' as a string
CpuList = Annotated[str, PlainValidator(
    lambda v: str(v) if isinstance(v, (str, int)) and not isinstance(v, bool)
    else _raise(_fail('CPU numbers like "1" or "0,1"', repr(v))))]
Text = str
# run.mode: its laws table is another section, so only the type is checked here
ModeName = Annotated[str, PlainValidator(
    lambda v: v if isinstance(v, str) else _raise(_fail('one of the keys of `laws`', repr(v))))]
AnyNumber, PositiveNumber, NonNegative = Number(), Number(positive=True), Number(minimum=0.0)
Pair, PositivePair, NonNegativePair = Vector(), Vector(positive=True), Vector(minimum=0.0)


class _Model(BaseModel):
    # defer_build: a model's validator is built when it first validates, not when the
    # class is created, so importing the schema stays cheap for every node process
    model_config = ConfigDict(strict=True, frozen=True, extra='forbid',
                              arbitrary_types_allowed=True, defer_build=True)

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes``, validated like the file (models are frozen)."""
        given = {key: getattr(self, key) for key in self.model_fields_set}
        return type(self).model_validate({**given, **changes})


# The base of every section: a law's own gains model (ControlLaw.Gains) derives from it
ConfigSection = _Model


# ------------------------------------------------------------------ the schema
class RobotParams(_Model):
    """Two-link arm of Table 1.  All arrays are (2,), joint order."""

    link_mass_kg: PositivePair
    link_length_m: PositivePair
    com_fraction: PositivePair
    inertia_coefficient: NonNegativePair
    gravity_mps2: NonNegative
    # The robot's names of joint 1 and joint 2, as its /joint_states ``name`` and its
    # effort controller's ``joints`` list them (ros2_control); the nodes pick these two
    # out of any larger JointState, and publish in this order.
    joint_names: JointNames = ('joint1', 'joint2')

    @property
    def com_length_m(self) -> np.ndarray:
        """l_ci, distance from joint i to the centre of mass of link i [m]."""
        return self.com_fraction * self.link_length_m

    @property
    def inertia_kgm2(self) -> np.ndarray:
        """I_i about the centre of mass [kg m^2]."""
        return self.inertia_coefficient * self.link_mass_kg * self.link_length_m ** 2

    def with_masses(self, link_mass_kg: np.ndarray) -> RobotParams:
        """The same arm with link masses ``link_mass_kg`` (2,) [kg], validated."""
        return self.replace(link_mass_kg=link_mass_kg)


class LoopParams(_Model):
    rate_hz: PositiveNumber                 # control and sampling rate; dt = 1 / rate_hz


class RunParams(_Model):
    mode: ModeName                          # a key of `laws` (checked in build_config)
    scenario: Text                          # a key of `scenarios` (checked in build_config)
    gains: Text                             # a key of controller `gains` (likewise)
    network: Text                           # a key of controller `nn` (likewise)
    wall_clock_gains: Text                  # what a wall-clock bringup gets (likewise)
    wall_clock_network: Text                # likewise, a key of controller `nn`
    duration_s: PositiveNumber
    settle_s: NonNegative
    latency_ms: NonNegative
    stability_error_bound_rad: PositiveNumber


class StopParams(_Model):
    """How the arm is stopped (rehab_safety.stop): category 0 cuts torque at once,
    category 1 brakes with tau = -D q' + G(q) to rest, then holds (``after_stop: hold``,
    power kept on: what IEC 60204-1 calls category 2) or cuts (``zero``).  Any other
    category is a ConfigError naming ``safety.stop.category``."""

    category: Annotated[int, PlainValidator(_check_stop_category)]   # 0 | 1 only
    damping_nms_per_rad: PositivePair        # D [N m s / rad]
    max_brake_torque_nm: PositivePair        # |D q'| is clipped here [N m]
    stop_time_s: PositiveNumber              # rest must be reached within this [s]
    capture_velocity_radps: PositiveNumber   # every |q'_i| at or below: spring to q_c joins
    rest_velocity_radps: PositiveNumber      # every |q'_i| at or below (captured): at rest
    after_stop: Choice('hold', 'zero')
    hold_stiffness_nm_per_rad: NonNegativePair  # K_hold of the capture spring [N m / rad]


class ResumeParams(_Model):
    """How the law takes the arm back after a watchdog stop ended by itself
    (rehab_controller.reentry): the reference re-aligned to the held arm and blended
    back over ``blend_s``, the torque ramped from the gravity torque over
    ``torque_ramp_s``."""

    blend_s: PositiveNumber                 # re-aligned reference back to q_d [s]
    torque_ramp_s: PositiveNumber           # G(q) -> the law's torque [s]
    late_sample_ms: PositiveNumber          # a sample older than this: hold, no law [ms]
    late_handover_steps: Integer(minimum=1)  # this many late in a row: hand over [steps]


class OutageParams(_Model):
    """A managed node that dies (bringup restarts it, rehab_bringup.respawn): the robot
    side holds the arm until a resume.  ``auto_resume``: bringup resumes by itself once
    the restarted node is active (simulation and tests only; IEC 60204-1 asks that a
    stop caused by a fault is not ended by itself); ``max_restarts_per_minute``: one more
    death within a minute ends the session."""

    auto_resume: Flag
    max_restarts_per_minute: Integer(minimum=1)


class SafetyParams(_Model):
    """Limits enforced around the laws, by the controller and by the plant/driver side.

    None of them can be changed at runtime (the nodes refuse such parameter changes).
    """

    torque_limit_nm: PositivePair           # |tau_i| is clipped here, on both sides
    position_limit_rad: PositivePair        # |q_i| beyond it: safe stop (latched)
    velocity_limit_radps: PositivePair      # |v_i| beyond it: safe stop (latched)
    measurement_timeout_ticks: Integer(minimum=1)  # controller: no fresh sample -> 0 Nm
    command_timeout_ticks: Integer(minimum=1)      # plant/driver: no fresh command -> stop
    startup_timeout_ticks: Integer(minimum=1)      # plant/driver: no command since start -> failed
    stop: StopParams                        # the reaction of both sides
    resume: ResumeParams                    # the law's re-entry after a watchdog stop
    outage: OutageParams                    # a node that died: restart, hold, resume
    # the robot's own limits (the robot side, on its sensors): beyond them it stops by
    # itself (latched); a joint's range need not be symmetric about 0
    plant_position_lower_rad: Pair
    plant_position_upper_rad: Pair
    plant_velocity_limit_radps: PositivePair
    stamp_window_s: PositiveNumber          # samples stamped further from our clock: dropped
    sample_noise_rad: NonNegative           # jump allowed beyond v_limit * elapsed [rad]
    sample_acceleration_limit_radps2: PositivePair  # a sample's reach off the line [rad/s^2]
    second_publisher_response: Choice('auto', 'stop', 'warn')  # auto: stop with wall clock

    @model_validator(mode='after')
    def _ranges_are_ranges(self) -> SafetyParams:
        lo, hi = self.plant_position_lower_rad, self.plant_position_upper_rad
        for j in range(2):
            if not lo[j] < hi[j]:
                raise _fail_at('plant_position_upper_rad', f'joint{j + 1}: upper {hi[j]} '
                                                           f'must be above lower {lo[j]}')
        return self


class Scenario(_Model):
    """A reference and an optional mass change of the plant (config/scenarios.yaml)."""

    name: Text = ''                         # filled in from its key
    reference: Choice('circle', 'step')
    amplitude_rad: Pair
    frequency_radps: NonNegative
    phase_rad: Pair
    offset_rad: Pair
    mass_change_time_s: AnyNumber           # negative: no mass change
    mass_change_link_mass_kg: PositivePair

    @property
    def has_mass_change(self) -> bool:
        return self.mass_change_time_s >= 0.0


class SharedParams(_Model):
    """The ``/**`` section: what every node receives."""

    robot: RobotParams
    loop: LoopParams
    run: RunParams
    safety: SafetyParams
    scenarios: dict[str, Scenario] = Field(min_length=1)
    # mode -> package.module:Class of a control law (rehab_config.registry)
    laws: dict[str, Text] = Field(min_length=1)


class UserForceParams(_Model):
    """f(t) = bias + sin_amp sin(w t) + cos_amp cos(w t) + d(t), d ~ N(0, std^2) [N]."""

    bias_n: Pair
    sin_amplitude_n: Pair
    cos_amplitude_n: Pair
    frequency_radps: NonNegative
    noise_std_n: NonNegative


class EndStopParams(_Model):
    """Mechanical joint range of the simulated arm: a stiff, damped contact beyond it.

    Inside [lower_rad, upper_rad] the contact torque is exactly zero, so a run that
    never reaches a stop is bit for bit the run without end stops.
    """

    enabled: Flag
    lower_rad: Pair                          # (2,) [rad]
    upper_rad: Pair                          # (2,) [rad]
    stiffness_nm_per_rad: PositivePair       # (2,) [N m / rad]
    damping_nms_per_rad: NonNegativePair     # (2,) [N m s / rad], only while in contact


class MujocoEffects(_Model):
    """Non-ideal effects of the MuJoCo arm (rehab_mujoco.plant), each (2,) in joint
    order where per joint.  All zero is the ideal rigid arm of Table 1."""

    # viscous joint friction: tau = -b q' [N m s / rad] (MuJoCo joint ``damping``)
    joint_damping_nms_per_rad: NonNegativePair
    # dry (Coulomb) friction: up to this torque opposes motion [N m] (``frictionloss``)
    coulomb_friction_nm: NonNegativePair
    # motor rotor and gear inertia reflected to the joint, added to M_ii [kg m^2]
    # (MuJoCo joint ``armature``)
    armature_kgm2: NonNegativePair
    # encoder resolution: the measured position is q rounded to 2 pi / counts [rad];
    # 0 = exact
    encoder_counts_per_rev: Integer(minimum=0)
    # white Gaussian noise added to the applied torque, one draw per tick [N m] (std)
    torque_noise_std_nm: NonNegativePair
    # position-periodic torque ripple (cogging): A_i sin(n q_i) [N m], n per joint rev
    torque_ripple_nm: NonNegativePair
    torque_ripple_cycles_per_rev: Integer(minimum=0)
    # a point mass at the end effector (the handle: a patient's hand, a tool) [kg]
    payload_kg: NonNegative
    # the true link masses are (1 + e_i / 100) of the model's (inertias follow) [%]
    link_mass_error_percent: Vector(minimum=-90.0)


class MujocoParams(_Model):
    """The MuJoCo plant (``--plant mujoco``): which set of effects it runs with."""

    effects: Text                                   # a key of effect_sets
    effect_sets: dict[str, MujocoEffects] = Field(min_length=1)

    @model_validator(mode='after')
    def _effects_is_a_set(self) -> MujocoParams:
        if self.effects not in self.effect_sets:
            raise _fail_at('effects', f'expected one of {sorted(self.effect_sets)}, '
                                      f'got {self.effects!r}')
        return self

    @property
    def active(self) -> MujocoEffects:
        """The effects in force (``effect_sets[effects]``)."""
        return self.effect_sets[self.effects]


def _check_node_ids(value: Any) -> tuple[int, int]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2 or len(set(value)) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 127
                   for v in value)):
        raise _fail('2 distinct CANopen node ids in 1..127', repr(value))
    return tuple(value)


def _check_counts(value: Any) -> tuple[int, int]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value)):
        raise _fail('2 integers >= 1', repr(value))
    return tuple(value)


class CanopenParams(_Model):
    """Two CiA 402 drives on a CANopen bus (``--plant canopen``, rehab_canopen): one
    per joint, in cyclic synchronous torque mode (docs/guides/canopen.md)."""

    interface: Text                          # python-can interface: socketcan | udp_multicast
    channel: Text                            # can0 | a multicast group (udp_multicast)
    port: Integer(minimum=1)                 # udp_multicast only: the UDP port
    node_ids: Annotated[tuple[int, int], PlainValidator(_check_node_ids)]  # joint order
    eds_file: Text                           # '' = the CiA 402 defaults (rehab_canopen.od)
    rated_torque_nm: PositivePair            # the motor's rated torque (0x6076) [N m]
    gear_ratio: PositivePair                 # motor revolutions per joint revolution
    # encoder counts per motor revolution (what the drive's 0x6064 counts)
    encoder_counts_per_rev: Annotated[tuple[int, int], PlainValidator(_check_counts)]
    # the shortest wall-clock control period the bus and drives keep (measured:
    # docs/benchmarks/canopen.md); a shorter 1 / loop.rate_hz is refused at configure
    min_period_s: PositiveNumber
    reply_wait_s: PositiveNumber             # lockstep: wait this long for a SYNC's TPDOs
    # a drive whose TPDO1 is missing this many ticks in a row is lost (a HardwareFault)
    lost_tpdo_ticks: Integer(minimum=1)
    sdo_wait_s: PositiveNumber               # start-up: an SDO answer, a 402 transition


class PlantParams(_Model):
    initial_position_rad: Pair
    initial_velocity_radps: Pair
    user_force: UserForceParams
    position_noise_std_rad: NonNegative
    seed: Integer(minimum=0)
    integrator_substeps: Integer(minimum=1)
    end_stops: EndStopParams
    mujoco: MujocoParams
    canopen: CanopenParams


class ObserverParams(_Model):
    epsilon: PositiveNumber
    lambda1: PositivePair
    discretization: Choice('zoh_newest', 'zoh_previous', 'foh', 'euler')


class GainSet(_Model):
    """Diagonals of K1 and K2, each (2,)."""

    k1: PositivePair
    k2: PositivePair


NETWORK_CENTERS = ('corners', 'grid')
_ZEROS_8 = np.zeros(8)
_ZEROS_8.setflags(write=False)
# the keys that only one kind of centres has
_CENTER_KEYS = {'corners': ('center_magnitude',), 'grid': ('grid_levels', 'grid_half_width')}


class NNParams(_Model):
    """One RBF network profile (controller.nn.<name>).

    S_k(Z) = exp(-||Z / input_scale - mu_k||^2 / eta_squared), mu_k either the 2^8
    corners of {-c, c}^8 (``centers: corners``, c = center_magnitude) or a grid with
    ``grid_levels[j]`` points spread evenly over [-grid_half_width[j], grid_half_width[j]]
    in coordinate j (``centers: grid``).  The weights are bounded by sigma-modification
    and, when ``weight_bound`` is finite, by projection onto ||W_i|| <= weight_bound.
    """

    centers: Choice(*NETWORK_CENTERS)
    center_magnitude: PositiveNumber = math.nan                 # corners only
    grid_levels: GridLevels = ()                                 # grid only, (8,)
    grid_half_width: Vector(minimum=0.0, length=8) = _ZEROS_8      # grid only, (8,)
    input_scale: Vector(positive=True, length=8)                # Z_j / input_scale[j]
    eta_squared: PositiveNumber
    sigma: PositivePair
    gamma: PositivePair
    weight_bound: Number(positive=True, allow_inf=True)         # inf: no projection

    @model_validator(mode='before')
    @classmethod
    def _keys_of_the_centres(cls, data: Any) -> Any:
        """Each kind of centres needs its own keys and takes none of the other's."""
        if isinstance(data, Mapping) and data.get('centers') in _CENTER_KEYS:
            kind = data['centers']
            for key in _CENTER_KEYS[kind]:
                if key not in data:
                    raise _fail_at(key, 'missing')
            for other, keys in _CENTER_KEYS.items():
                for key in keys if other != kind else ():
                    if key in data:
                        raise _fail_at(key, f'unknown key (centers: {kind} takes '
                                            f'{list(_CENTER_KEYS[kind])})')
        return data

    @property
    def structure(self) -> tuple:
        """What fixes the basis functions (not the adaptation): equal means same S(Z)."""
        return (self.centers, self.center_magnitude, self.grid_levels,
                tuple(self.grid_half_width.tolist()), tuple(self.input_scale.tolist()),
                self.eta_squared)


class RobustParams(_Model):
    term: Choice('paper', 'bounded', 'none')
    sign: Choice('sign', 'boundary_layer')
    boundary_layer_width: PositiveNumber    # [rad/s]
    force_bound_n: NonNegativePair


class ControllerSection(_Model):
    """The ``controller`` node section as the file has it (every network profile)."""

    nn: dict[str, NNParams] = Field(min_length=1)
    robust: RobustParams
    # profile -> mode -> that law's gains, checked against its model (ControlLaw.Gains)
    # in build_config, where the laws table is known
    gains: dict[str, dict[str, dict[str, Any]]]
    model_based_knows_mass_change: Flag


class ControllerParams(_Model):
    nn: NNParams                            # the profile run.network selects
    networks: dict[str, NNParams]           # every profile of controller.nn
    robust: RobustParams
    gains: dict[str, dict[str, Any]]        # profile -> mode -> the law's Gains model
    model_based_knows_mass_change: Flag

    def gain_set(self, profile: str, mode: str) -> Any:
        """The gains of law ``mode`` in ``profile`` (a GainSet, or the law's own model).

        Asked for when the law is built, not in build_config: a node other than the
        controller sees the default files' controller section, without a file's gains."""
        try:
            return self.gains[profile][mode]
        except KeyError:
            raise ConfigError(f'controller.gains.{profile}.{mode}: missing (the gains of '
                              f'law {mode!r} in profile {profile!r})') from None


class NoParams(_Model):
    """A node section with no keys of its own (reference, recorder, live)."""


class ParameterTree(_Model):
    """A whole parameter tree: ``/**`` and one section per node."""

    shared: SharedParams = Field(alias=SHARED)
    plant: PlantParams
    reference: NoParams
    observer: ObserverParams
    controller: ControllerSection
    recorder: NoParams
    live: NoParams                          # the live-view bridge (bringup --live)


class RuntimeParams(_Model):
    """Process options, ``-p runtime.<key>:=<value>``: set by bringup, never in config/."""

    clock: Choice('sim', 'wall') = 'sim'
    log_dir: Text = ''                      # the node's per-tick log goes here ('' = none)
    respawned: Flag = False                 # bringup restarted this node: its log appends
    autostart: Flag = True                  # configure + activate itself (False: bringup does)
    # managed: the activation blocks until connected (bringup's own graph, where nothing
    # flows before the plant starts); false: it connects in the background (a driver
    # already publishing would otherwise queue samples behind a blocked executor)
    activation_wait: Flag = True
    expect_readers: Text = ''               # every node: topic=count,... its writers wait for
    clock_period_ticks: Integer(minimum=1) = 1  # plant: /clock every N ticks
    backend: Text = 'sim'                   # plant: its hardware (rehab_hardware.BACKENDS)
    modules: Text = ''                      # composed process: comma-separated node modules
    # real time (rehab_node_base/realtime.py checks the values in detail)
    rt_priority: Integer(minimum=0) = 0     # SCHED_FIFO priority 1..99; 0 = off
    rt_cpus: CpuList = ''                   # CPU affinity, e.g. '1' or '0,1'; '' = off
    rt_lock_memory: Flag = False            # mlockall
    # live view (rehab_live/bridge_node.py)
    host: Text = '127.0.0.1'
    port: Integer(minimum=1) = 8765
    rate_hz: PositiveNumber = 50.0
    # recorder (rehab_recording/recorder_node.py)
    bag_dir: Text = ''                      # '' = recordings/<time stamp>
    # wall clock, recorded: every node rings its per-tick topics' bytes here
    # (rehab_node_base/tap.py), and the recorder reads tap_topics from the rings
    tap_dir: Text = ''
    tap_topics: Text = ''                   # recorder: comma-separated topics
    params_file: Text = ''                  # copied into the bag as params.yaml
    bag_compression: Choice('zstd', 'none') = 'zstd'   # MCAP chunk compression
    max_bag_duration_s: NonNegative = 0.0  # split the bag into files this long (0: no)
    max_bag_size_mb: NonNegative = 0.0     # ... or this large [10^6 bytes] (0: no)
    drain_on_signal: Flag = True            # SIGINT/SIGTERM: drain before closing the bag
    batch_period_s: PositiveNumber = 0.01   # messages collect this long before one take
    lag_warn_s: PositiveNumber = 0.5
    flush_period_s: PositiveNumber = 0.5
    drain_idle_s: PositiveNumber = 0.3
    drain_max_s: PositiveNumber = 5.0
    ready_grace_s: NonNegative = 0.25       # recorder: after its readers matched, at activation
    ready_timeout_s: PositiveNumber = 30.0  # a managed activation's connection wait, at most


# ----------------------------------------------------------- the assembled view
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
    laws: dict[str, str] = field(default_factory=dict)   # mode -> package.module:Class
    tree: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def scenario(self) -> Scenario:
        return self.scenarios[self.run.scenario]

    @property
    def gain_set(self) -> Any:
        """The gains of this run's law in its profile (``run.gains``)."""
        return self.controller.gain_set(self.run.gains, self.run.mode)

    @property
    def law(self) -> Any:
        """The registered law of ``run.mode`` (a rehab_config.registry.LawSpec):
        its class, label, style and capabilities."""
        return law_spec(self.run.mode, self.laws)

    @property
    def ticks(self) -> int:
        return int(round(self.run.duration_s * self.rate_hz))


_KIND = {'string_type': 'a string', 'dict_type': 'a mapping', 'model_type': 'a mapping',
         'model_attributes_type': 'a mapping', 'too_short': 'at least one entry',
         'float_type': 'a number', 'int_type': 'an integer', 'bool_type': 'true or false',
         'finite_number': 'a finite number'}


_QUOTED = re.compile(r"'([^']*)'")


def _expected(error: Mapping) -> str:
    """What pydantic's error says was expected, in the words of the schema."""
    kind, ctx = error['type'], error.get('ctx') or {}
    if kind == 'greater_than':
        return 'a positive number' if ctx['gt'] == 0 else f"a number > {ctx['gt']}"
    if kind == 'greater_than_equal':
        whole = isinstance(ctx['ge'], int)
        return f"{'an integer' if whole else 'a number'} >= {ctx['ge']}"
    if kind == 'literal_error':     # ctx: "'sim' or 'wall'", said as build_config says it
        return f'one of {_QUOTED.findall(ctx["expected"])}'
    return _KIND.get(kind, error['msg'])


def _keys_at(model: Any, loc: tuple) -> list[str]:
    """The keys the model nested at ``loc`` (an error location) takes."""
    for part in loc:
        if isinstance(model, tuple):             # this part is the entry's name
            model = model[1]
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return []
        fields = {(f.alias or name): f for name, f in model.model_fields.items()}
        if part not in fields:
            return []
        model = fields[part].annotation
        if typing.get_origin(model) is dict:     # dict[str, Model]: skip the entry's name
            model = ('entry', typing.get_args(model)[1])
    if isinstance(model, tuple):
        return []
    if isinstance(model, type) and issubclass(model, BaseModel):
        return [f.alias or name for name, f in model.model_fields.items()]
    return []


def _did_you_mean(key: Any, known: Iterable[str]) -> str:
    """' (did you mean `torque_limit_nm`?)' for a near miss, else ''."""
    close = difflib.get_close_matches(str(key), list(known), n=1, cutoff=0.6)
    return f' (did you mean `{close[0]}`?)' if close else ''


def _validate(model: type[_Model], data: Mapping, prefix: str = '') -> Any:
    """``model.model_validate(data)``; the first error as ``ConfigError('key: ...')``."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        first = err.errors(include_url=False)[0]
        key = '.'.join([prefix] * bool(prefix) + [str(p) for p in first['loc'] if p != SHARED])
        if first['type'] == 'config':
            problem = first['msg']
        elif first['type'] == 'config_key':
            key, problem = '.'.join([key, first['ctx']['key']]), first['ctx']['problem']
        elif first['type'] == 'missing':
            problem = 'missing'
        elif first['type'] == 'extra_forbidden':
            problem = 'unknown key' + _did_you_mean(first['loc'][-1],
                                                    _keys_at(model, first['loc'][:-1]))
        else:
            problem = f"expected {_expected(first)}, got {first['input']!r}"
        raise ConfigError(f'{key}: {problem}') from None


# ------------------------------------------------------------------------ file level
# libyaml's safe loader when PyYAML has it (the same safe constructor, in C: every node
# process reads config/ at start-up)
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_tree(paths: Iterable[str | Path]) -> dict:
    """Read ROS 2 parameter files and merge them in order (later files win)."""
    tree: dict = {}
    for path in paths:
        path = Path(path)
        try:
            with path.open() as stream:
                data = yaml.load(stream, Loader=_SAFE_LOADER)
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


def build_config(tree: Mapping) -> StackConfig:
    """Validate a whole parameter tree (as :func:`load_tree` returns it)."""
    unknown = sorted(set(tree) - {SHARED, *NODE_NAMES})
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown node name'
                          f'{_did_you_mean(unknown[0], NODE_NAMES)} '
                          f'(known: {[SHARED, *NODE_NAMES]})')
    checked = _validate(ParameterTree, {n: tree.get(n) or {} for n in (SHARED, *NODE_NAMES)})
    shared, section = checked.shared, checked.controller
    run = shared.run
    # the references between sections, which no single model can see
    if run.scenario not in shared.scenarios:
        raise ConfigError(f'run.scenario: expected one of {sorted(shared.scenarios)}, '
                          f'got {run.scenario!r}')
    if run.settle_s >= run.duration_s:
        raise ConfigError(f'run.settle_s: expected less than run.duration_s '
                          f'({run.duration_s}), got {run.settle_s}')
    for key in ('network', 'wall_clock_network'):
        if getattr(run, key) not in section.nn:
            raise ConfigError(f'run.{key}: expected one of {sorted(section.nn)}, '
                              f'got {getattr(run, key)!r}')
    for key in ('gains', 'wall_clock_gains'):
        if getattr(run, key) not in section.gains:
            raise ConfigError(f'run.{key}: expected one of {sorted(section.gains)}, '
                              f'got {getattr(run, key)!r}')
    gains = _law_gains(shared.laws, run, section.gains)
    controller = ControllerParams(nn=section.nn[run.network], networks=section.nn,
                                  robust=section.robust, gains=gains,
                                  model_based_knows_mass_change=section.model_based_knows_mass_change)
    scenarios = {name: s.model_copy(update={'name': name})
                 for name, s in shared.scenarios.items()}
    return StackConfig(robot=shared.robot, rate_hz=shared.loop.rate_hz, run=run,
                       scenarios=scenarios, plant=checked.plant, observer=checked.observer,
                       controller=controller, safety=shared.safety, laws=dict(shared.laws),
                       tree=copy.deepcopy(dict(tree)))


def _law_gains(laws: Mapping[str, str], run: RunParams, profiles: Mapping) -> dict:
    """Each profile's gains, validated by their law's model; ``run.mode`` a law of the
    table with gains in ``run.gains``.  Imports every law of the table: a bad entry fails
    here, named."""
    specs = law_specs(laws)
    if run.mode not in specs:
        raise ConfigError(f'run.mode: expected one of {list(specs)} (the laws table), '
                          f'got {run.mode!r}{_did_you_mean(run.mode, specs)}')
    checked: dict[str, dict] = {}
    for profile, entries in profiles.items():
        checked[profile] = {}
        for mode, values in entries.items():
            key = f'controller.gains.{profile}.{mode}'
            if mode not in specs:
                raise ConfigError(f'{key}: not a law of the laws table'
                                  f'{_did_you_mean(mode, specs)} (laws: {list(specs)})')
            checked[profile][mode] = _validate(specs[mode].gains_model, values, prefix=key)
    return checked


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
    shared = {k: nested.pop(k) for k in SharedParams.model_fields if k in nested}
    tree = load_tree(DEFAULT_CONFIG_FILES)
    tree[SHARED] = merge_trees(tree.get(SHARED, {}), shared)
    tree[node] = merge_trees(tree.get(node, {}), nested) if node in tree else nested
    return build_config(tree)


def runtime_params(options: Mapping[str, Any]) -> RuntimeParams:
    """Validate process options: ``{'clock': 'wall', ...}`` (the part after ``runtime.``)."""
    return _validate(RuntimeParams, options, prefix=RUNTIME_PREFIX.rstrip('.'))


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
