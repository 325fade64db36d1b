"""The simulated robot: integrates (10) tick by tick and produces measurements."""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from rehab_config.schema import PlantParams, RobotParams, Scenario, StackConfig
from rehab_config.user_force import UserForce
from rehab_plant.actuation import ActuationDelay
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.end_stops import make_arm

__all__ = ['Measurement', 'SimulatedPlant', 'apply', 'noise_generators']


def noise_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The user-force and the position-noise generators of ``plant.seed``."""
    force_rng, position_rng = (np.random.default_rng(s)
                               for s in np.random.SeedSequence(seed).spawn(2))
    return force_rng, position_rng


class Measurement(NamedTuple):
    """What the robot's sensors report at the start of tick k."""

    tick: int
    t_s: float
    position_rad: np.ndarray      # (2,), with measurement noise if configured
    velocity_radps: np.ndarray    # (2,), exact; only published with a velocity sensor
    force_n: np.ndarray           # (2,), the handle force acting over [t_k, t_k+1)


class SimulatedPlant:
    """True state of the arm plus its sensors.

    Integration: the torque pieces of a tick (see ActuationDelay) and the user force
    are held constant (zero-order hold), and each piece is integrated with classic
    RK4.  The open-loop arm is not stiff (its fastest mode is about 10 rad/s, so
    h*lambda ~ 0.01 at 1 ms); one 1 ms RK4 step differs from 100 finer steps by
    about 2e-10 rad in the paper's operating range and 2e-7 at the 50 N m torque
    limit (tests/test_dynamics.py), far below every effect we measure.
    """

    @classmethod
    def from_config(cls, cfg: StackConfig) -> SimulatedPlant:
        """The plant of a StackConfig: its robot, plant section, scenario and dt."""
        return cls(cfg.robot, cfg.plant, cfg.scenario, cfg.dt_s)

    def __init__(self, robot: RobotParams, params: PlantParams, scenario: Scenario,
                 dt_s: float):
        """
        Parameters
        ----------
        robot : RobotParams
            The true arm (Table 1); the scenario's mass change replaces its masses.
        params : PlantParams
            Initial state, user force, sensor noise, seed and RK4 sub-steps.
        scenario : Scenario
            When (and to what) the link masses change.
        dt_s : float
            Tick length [s].
        """
        self.params = params
        self.scenario = scenario
        self.dt_s = dt_s
        self.substeps = params.integrator_substeps
        stops = params.end_stops
        self._arm_nominal = make_arm(robot, stops)
        self._arm_changed = (make_arm(robot.with_masses(scenario.mass_change_link_mass_kg),
                                      stops)
                             if scenario.has_mass_change else self._arm_nominal)
        # the arm changes from this time on [s] (inf: never); read every tick
        self._change_s = (scenario.mass_change_time_s - 1e-12 if scenario.has_mass_change
                          else math.inf)
        force_rng, position_rng = noise_generators(params.seed)
        self._force = UserForce(params.user_force, force_rng)
        self._position_rng = position_rng
        q0, dq0 = params.initial_position_rad, params.initial_velocity_radps
        self._state = (float(q0[0]), float(q0[1]), float(dq0[0]), float(dq0[1]))
        self.tick = 0
        self._force_now: np.ndarray | None = None

    @property
    def t_s(self) -> float:
        """Time of the current tick, t_k = k dt [s]."""
        return self.tick * self.dt_s

    @property
    def position_rad(self) -> np.ndarray:
        """True joint positions q(t_k), (2,) [rad] (without sensor noise)."""
        return np.array(self._state[:2])

    @property
    def state_values(self) -> tuple[float, float, float, float]:
        """The true state (q1, q2 [rad], q1', q2' [rad/s]) at t_k, plain floats."""
        return self._state

    @property
    def velocity_radps(self) -> np.ndarray:
        """True joint velocities q'(t_k), (2,) [rad/s]."""
        return np.array(self._state[2:])

    def arm(self, t_s: float) -> TwoLinkArm:
        """The dynamics in force at time ``t_s`` (changes at mass_change_time_s)."""
        if t_s >= self._change_s:
            return self._arm_changed
        return self._arm_nominal

    def sample(self) -> Measurement:
        """Read the sensors at t_k.  Call once per tick, before :meth:`step`."""
        y1, y2, f1, f2 = self.sample_values()
        return Measurement(self.tick, self.t_s, np.array((y1, y2)), np.array(self._state[2:]),
                           np.array((f1, f2)))   # fresh arrays every tick: no aliasing

    def sample_values(self) -> tuple[float, float, float, float]:
        """:meth:`sample` on plain floats: the measured positions and the handle force,
        (x1_1 [rad], x1_2 [rad], f_x [N], f_y [N]); the velocity is ``_state[2:]``."""
        self._force_now = f = self._force.sample_values(self.t_s)
        q1, q2 = self._state[:2]
        if self.params.position_noise_std_rad > 0.0:
            n1, n2 = self._position_rng.normal(
                0.0, self.params.position_noise_std_rad, size=2).tolist()
            q1, q2 = q1 + n1, q2 + n2
        return q1, q2, f[0], f[1]

    def step(self, torque_pieces: Sequence[tuple[float, np.ndarray]]) -> None:
        """Advance from t_k to t_k+1; call :meth:`sample` first.

        Parameters
        ----------
        torque_pieces : sequence of (float, (2,) array_like)
            (duration [s], torque [N m]) pieces that fill the tick in order, as
            :meth:`ActuationDelay.segments` (or ``segments_values``) returns them;
            durations sum to dt.
        """
        if self._force_now is None:
            raise RuntimeError('SimulatedPlant.step() called without sample() first')
        arm = self.arm(self.t_s)
        f1, f2 = self._force_now
        state = self._state
        for duration_s, torque in torque_pieces:
            h = duration_s / self.substeps
            tau1, tau2 = float(torque[0]), float(torque[1])
            for _ in range(self.substeps):
                state = arm.rk4_step(state, h, tau1, tau2, f1, f2)
        self._state = state
        self.tick += 1
        self._force_now = None


def apply(plant: SimulatedPlant, delay: ActuationDelay, torque_nm: np.ndarray) -> None:
    """Step 4 of a tick: the torque acts on the arm over [t_k, t_k+1), delayed.

    Parameters
    ----------
    plant : SimulatedPlant
        Sampled this tick (:meth:`SimulatedPlant.sample`).
    delay : ActuationDelay
        The sensor-to-torque latency.
    torque_nm : (2,) array_like
        The torque computed from this tick's sample [N m].
    """
    plant.step(delay.segments_values(float(torque_nm[0]), float(torque_nm[1])))
