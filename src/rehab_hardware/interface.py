"""The hardware interface of the robot side, in ros2_control's shape (no rclpy).

A *backend* reads and writes one robot's hardware, and nothing else.  The robot side
(``rehab_robot``) owns the loop and every duty of the driver contract: the 1 kHz
schedule and its real-time priority, the zero-order hold, the clamp, the command
watchdog, the start-up hold, the robot's own limits, the e-stop latch, the category-1
stop with gravity compensation, the lifecycle, the log and the statistics.  A backend
holds no safety code (``tests/test_layout.py`` checks it).

As a ros2_control ``SystemInterface``: :meth:`on_configure` once, :meth:`on_activate`
when time starts, :meth:`on_deactivate` at the end; then, every tick k of period dt,

    reading = read(t_k)          # the sensors at t_k = k dt
    write(torque)                # acts over [t_k, t_k + dt)

The robot side always calls ``read`` before ``write`` of the same tick, once each.

**Conventions** (the contract; docs/reference/topics.md):

* joints in the order of ``robot.joint_names`` (joint 1 at the base);
* position [rad]: 0 with the link along its parent's +x axis (link 1 horizontal);
  positive lifts the link towards +z (the paper's y, up, against gravity);
* velocity [rad/s]: the time derivative of that position, same sign;
* torque [N m], at the joint (after any gear): positive accelerates q positively;
* force [N]: the patient's force on the handle in the base frame's (x, z) plane,
  the paper's f = (f_x, f_y).

**Lockstep**: a simulator whose time moves only when it is written to sets
``lockstep_capable`` (the deterministic sim clock); real hardware cannot.

**Faults**: ``read`` or ``write`` raise :class:`HardwareFault` for what the hardware
reports (a drive fault, a lost frame); the robot side stops the arm and names it.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ['BACKENDS', 'HardwareFault', 'HardwareInterface', 'Reading', 'backend_class',
           'load_backend']


class HardwareFault(RuntimeError):
    """The hardware reports a fault (the message names it); the robot side stops."""


@dataclass(frozen=True, slots=True)
class Reading:
    """The sensors at one tick.

    ``position_rad`` (2,): the joint encoders; ``velocity_radps`` (2,) or None (no
    velocity sensor: the robot side differentiates positions for its own limits and
    stop); ``force_n`` (2,) or None (no handle force sensor); ``true_*``: a
    simulator's ground truth, for the log and /plant/ground_truth (None on hardware,
    where the measurement is the best truth there is).
    """

    position_rad: np.ndarray
    velocity_radps: np.ndarray | None = None
    force_n: np.ndarray | None = None
    true_position_rad: np.ndarray | None = None
    true_velocity_radps: np.ndarray | None = None


class HardwareInterface:
    """Base class of a backend: override :meth:`read` and :meth:`write`.

    Optional: ``gravity(q) -> G(q)`` (2,) [N m], the arm's own gravity model for the
    stop's compensation (without it the robot side computes G from the robot
    description, or refuses to start); :meth:`stop_engaged` and :meth:`stop_released`,
    to use the hardware's own stop as well (a drive's quick stop); :meth:`report`, facts
    for the summary.
    """

    lockstep_capable: ClassVar[bool] = False
    name: ClassVar[str] = 'hardware'
    # Set by the robot side before on_configure: True when it runs in lockstep (time
    # moves only when the backend is written).  A fieldbus backend needs it: in lockstep
    # it waits for its drives' answers, on the wall clock it must keep the period.
    lockstep: bool = False
    # The shortest control period this backend keeps on the wall clock [s] (0: any),
    # valid after on_configure; a backend refuses a shorter one there (ConfigError).
    min_period_s: float = 0.0

    def __init_subclass__(cls, name: str | None = None, lockstep_capable: bool | None = None,
                          **kwargs) -> None:
        """``class Arm(HardwareInterface, name='my arm', lockstep_capable=True)``."""
        super().__init_subclass__(**kwargs)
        if name is not None:
            cls.name = name
        if lockstep_capable is not None:
            cls.lockstep_capable = lockstep_capable

    def on_configure(self, cfg) -> None:
        """Open the hardware for ``cfg`` (rehab_config.schema.StackConfig)."""

    def on_activate(self) -> None:
        """Time starts: enable the actuators."""

    def on_deactivate(self) -> None:
        """Time has ended, the arm is stopped: disable the actuators, close."""

    def read(self, t_s: float) -> Reading:
        raise NotImplementedError

    def write(self, torque_nm: np.ndarray) -> None:
        raise NotImplementedError

    def stop_engaged(self, reason: str) -> None:
        """The robot side has begun a stop (its own torque does it; this is extra)."""

    def stop_released(self) -> None:
        """The robot side's stop has ended (the law's torque acts again): leave the
        hardware's own stop, if :meth:`stop_engaged` engaged one."""

    def report(self) -> dict:
        """What the run summary's robot section shows of this backend."""
        return {}


# ``bringup.py --plant NAME``: the shipped backends; any other ``package.module:Class``
BACKENDS = {
    'sim': 'rehab_plant.backend:SimulatedArm',
    'mujoco': 'rehab_mujoco.backend:MujocoArm',
    'canopen': 'rehab_canopen.backend:CanopenArm',
}


def backend_class(spec: str) -> type:
    """The backend class of a shipped name or ``package.module:Class`` (ValueError,
    naming the spec, if there is none)."""
    target = BACKENDS.get(spec, spec)
    module_name, sep, class_name = target.partition(':')
    if not sep or not module_name or not class_name:
        raise ValueError(f'backend {spec!r}: expected one of {sorted(BACKENDS)} or '
                         f'package.module:Class')
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f'backend {spec!r}: cannot load {target} ({err})') from err
    for method in ('read', 'write'):
        if not callable(getattr(cls, method, None)):
            raise ValueError(f'backend {target}: no {method}() method')
    return cls


def load_backend(spec: str) -> HardwareInterface:
    """A new backend from a shipped name or ``package.module:Class``."""
    return backend_class(spec)()
