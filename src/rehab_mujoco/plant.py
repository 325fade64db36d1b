"""The arm as MuJoCo simulates it: the URDF of robot_description, stepped at 1 kHz.

An independent physics engine instead of the closed-form equations the model-based law
inverts, plus the non-ideal effects of ``plant.mujoco`` (rehab_config.MujocoEffects):
viscous damping, Coulomb friction (``frictionloss``), armature, encoder quantisation,
torque noise and ripple, a payload at the end effector, a per-link mass error, and the
scenario's mass change.  No rclpy; the same sample/step interface as the simulated
plant, so the offline loop (``ClosedLoop(cfg, plant=...)``) and the driver node
(rehab_mujoco.backend) run it unchanged.

Conventions: the URDF's x-z plane is the paper's plane (its y is the world's z), so the
handle force f = (f_x, f_y) of the paper acts on the arm as the world force
(-f_x, 0, -f_y) at the end effector (M q'' = tau - J^T f, Eq. (10)).  MuJoCo integrates
with RK4 at a 1 ms step (``opt.timestep`` set to each torque piece's duration when an
emulated latency splits a tick); the torque, force, noise and ripple are held over the
piece (zero-order hold).  The joint range is the mechanical range
(``plant.end_stops``), enforced by MuJoCo's own soft limit (its default impedance, not
the simulated plant's spring), inactive inside the range.

Deterministic: MuJoCo runs single-threaded, and every random draw comes from streams
seeded by ``plant.seed`` (user force, position noise, torque noise).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from rehab_config.schema import (
    EndStopParams,
    MujocoEffects,
    PlantParams,
    RobotParams,
    SafetyParams,
    Scenario,
    StackConfig,
)
from rehab_config.user_force import UserForce
from rehab_mujoco.robot_description import END_EFFECTOR, LINK_NAMES, urdf_from_config

__all__ = ['MujocoPlant', 'Measurement', 'build_model', 'set_link_masses']
# a payload is a small solid sphere, not a point: MuJoCo wants positive inertia [m]
PAYLOAD_RADIUS_M = 0.03


class Measurement(NamedTuple):
    """What the arm's sensors report at the start of tick k (as the simulated plant's)."""

    tick: int
    t_s: float
    position_rad: np.ndarray      # (2,), quantised / noisy as configured
    velocity_radps: np.ndarray    # (2,), exact (a tachometer), published only when used
    force_n: np.ndarray           # (2,), the handle force over [t_k, t_k+1)


def _true_masses(link_mass_kg: np.ndarray, effects: MujocoEffects) -> np.ndarray:
    return np.asarray(link_mass_kg, dtype=float) * (1.0 + effects.link_mass_error_percent
                                                    / 100.0)


def build_model(robot: RobotParams, safety: SafetyParams, stops: EndStopParams,
                effects: MujocoEffects) -> mujoco.MjModel:
    """The MuJoCo model of the URDF of ``robot``, with ``effects`` and the end stops."""
    spec = mujoco.MjSpec.from_string(urdf_from_config(robot, safety))
    spec.compiler.fusestatic = False          # keep end_effector: the force acts there
    spec.option.timestep = 1e-3
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    for i, joint in enumerate(spec.joints):
        # [linear, higher-order terms] in MuJoCo 4: only the linear term (viscous)
        joint.damping = [float(effects.joint_damping_nms_per_rad[i]), 0.0, 0.0]
        joint.frictionloss = float(effects.coulomb_friction_nm[i])
        joint.armature = float(effects.armature_kgm2[i])
        if stops.enabled:
            joint.range = [float(stops.lower_rad[i]), float(stops.upper_rad[i])]
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        else:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    handle = spec.body(END_EFFECTOR)
    handle.explicitinertial = True
    handle.ipos = [0.0, 0.0, 0.0]              # its centre of mass is the handle point
    handle.mass = float(effects.payload_kg)
    sphere = 0.4 * float(effects.payload_kg) * PAYLOAD_RADIUS_M ** 2
    handle.inertia = [sphere] * 3
    model = spec.compile()
    set_link_masses(model, _true_masses(robot.link_mass_kg, effects))
    return model


def set_link_masses(model: mujoco.MjModel, link_mass_kg: np.ndarray) -> None:
    """Give the links masses ``link_mass_kg`` (2,) [kg], in place, with I = c m l^2 (as
    the config defines I, so the inertias scale with the mass); MuJoCo reads both at
    every step.  The compiled model holds the principal inertias in an order of its
    own, so all three are scaled by m_new / m_now rather than written by axis."""
    for i, name in enumerate(LINK_NAMES):
        body = model.body(name).id
        mass = float(link_mass_kg[i])
        model.body_inertia[body] *= mass / float(model.body_mass[body])
        model.body_mass[body] = mass
    mujoco.mj_setConst(model, mujoco.MjData(model))


class MujocoPlant:
    """The MuJoCo arm and its sensors, tick by tick (the simulated plant's interface)."""

    @classmethod
    def from_config(cls, cfg: StackConfig, effects: MujocoEffects | None = None
                    ) -> MujocoPlant:
        """The plant of a StackConfig; ``effects`` default: ``plant.mujoco``'s active set."""
        return cls(cfg.robot, cfg.safety, cfg.plant, cfg.scenario, cfg.dt_s,
                   effects or cfg.plant.mujoco.active)

    def __init__(self, robot: RobotParams, safety: SafetyParams, params: PlantParams,
                 scenario: Scenario, dt_s: float, effects: MujocoEffects):
        """
        Parameters
        ----------
        robot, safety : RobotParams, SafetyParams
            The arm of the URDF and its limits.
        params : PlantParams
            Initial state, user force, sensor noise, seed and end stops (``mujoco`` is
            not read: ``effects`` is).
        scenario : Scenario
            When (and to what) the link masses change.
        dt_s : float
            Tick length [s].
        effects : MujocoEffects
            The non-ideal effects.
        """
        self.robot, self.params, self.scenario, self.effects = robot, params, scenario, effects
        self.dt_s = dt_s
        self.model = build_model(robot, safety, params.end_stops, effects)
        self.data = mujoco.MjData(self.model)
        self._handle = self.model.body(END_EFFECTOR).id
        # streams 0 and 1 are the simulated plant's: the same f(t) and position noise
        force_rng, position_rng, torque_rng = (np.random.default_rng(s) for s in
                                               np.random.SeedSequence(params.seed).spawn(3))
        self._force = UserForce(params.user_force, force_rng)
        self._position_rng, self._torque_rng = position_rng, torque_rng
        counts = effects.encoder_counts_per_rev
        self._resolution = 2.0 * math.pi / counts if counts else 0.0
        self._noise = tuple(float(v) for v in effects.torque_noise_std_nm)
        self._ripple = tuple(float(v) for v in effects.torque_ripple_nm)
        self._ripple_n = float(effects.torque_ripple_cycles_per_rev)
        self._changed = False
        self.data.qpos[:] = params.initial_position_rad
        self.data.qvel[:] = params.initial_velocity_radps
        mujoco.mj_forward(self.model, self.data)
        self.tick = 0
        self._force_now: tuple[float, float] | None = None

    # ------------------------------------------------------------------ state
    @property
    def t_s(self) -> float:
        """Time of the current tick, t_k = k dt [s]."""
        return self.tick * self.dt_s

    @property
    def position_rad(self) -> np.ndarray:
        """True joint positions q(t_k), (2,) [rad]."""
        return self.data.qpos.copy()

    @property
    def velocity_radps(self) -> np.ndarray:
        """True joint velocities q'(t_k), (2,) [rad/s]."""
        return self.data.qvel.copy()

    @property
    def state_values(self) -> tuple[float, float, float, float]:
        """The true state (q1, q2 [rad], q1', q2' [rad/s]) at t_k, plain floats."""
        q, v = self.data.qpos, self.data.qvel
        return float(q[0]), float(q[1]), float(v[0]), float(v[1])

    def gravity_nm(self, q: np.ndarray) -> np.ndarray:
        """G(q) of the true arm (with payload and mass error) [N m], for a driver's own
        gravity-compensated stop: MuJoCo's bias force at zero velocity."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = q
        mujoco.mj_forward(self.model, data)
        return data.qfrc_bias.copy()

    # --------------------------------------------------------------- sensors
    def sample(self) -> Measurement:
        """Read the sensors at t_k.  Call once per tick, before :meth:`step`."""
        y1, y2, f1, f2 = self.sample_values()
        return Measurement(self.tick, self.t_s, np.array((y1, y2)), self.velocity_radps,
                           np.array((f1, f2)))

    def sample_values(self) -> tuple[float, float, float, float]:
        """:meth:`sample` on plain floats: (x1_1, x1_2 [rad], f_x, f_y [N])."""
        t_s = self.t_s
        if self.scenario.has_mass_change and not self._changed \
                and t_s >= self.scenario.mass_change_time_s - 1e-12:
            set_link_masses(self.model, _true_masses(
                self.scenario.mass_change_link_mass_kg, self.effects))
            self._changed = True
        self._force_now = f = self._force.sample_values(t_s)
        q1, q2 = float(self.data.qpos[0]), float(self.data.qpos[1])
        if self._resolution:
            r = self._resolution
            q1, q2 = round(q1 / r) * r, round(q2 / r) * r
        if self.params.position_noise_std_rad > 0.0:
            n1, n2 = self._position_rng.normal(
                0.0, self.params.position_noise_std_rad, size=2).tolist()
            q1, q2 = q1 + n1, q2 + n2
        return q1, q2, float(f[0]), float(f[1])

    # ------------------------------------------------------------------ step
    def step(self, torque_pieces: Sequence[tuple[float, Sequence[float]]]) -> None:
        """Advance from t_k to t_k+1; call :meth:`sample` first.

        Parameters
        ----------
        torque_pieces : sequence of (float, (2,) array_like)
            (duration [s], commanded torque [N m]) pieces filling the tick in order.
        """
        if self._force_now is None:
            raise RuntimeError('MujocoPlant.step() called without sample() first')
        model, data = self.model, self.data
        f1, f2 = self._force_now
        data.xfrc_applied[self._handle, 0] = -f1
        data.xfrc_applied[self._handle, 2] = -f2
        noise = (self._torque_rng.normal(0.0, 1.0, size=2) * self._noise
                 if any(self._noise) else (0.0, 0.0))
        for duration_s, torque in torque_pieces:
            q1, q2 = float(data.qpos[0]), float(data.qpos[1])
            ripple = ((self._ripple[0] * math.sin(self._ripple_n * q1),
                       self._ripple[1] * math.sin(self._ripple_n * q2))
                      if self._ripple_n else (0.0, 0.0))
            data.qfrc_applied[0] = float(torque[0]) + noise[0] + ripple[0]
            data.qfrc_applied[1] = float(torque[1]) + noise[1] + ripple[1]
            model.opt.timestep = duration_s
            mujoco.mj_step(model, data)
        self.tick += 1
        self._force_now = None
