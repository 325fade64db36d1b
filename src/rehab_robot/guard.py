"""The robot side's command guard: clamp, own limits, watchdog, e-stop, own stop.

What the actuator side of a real robot must do whatever the controller sends, and
without it: never exceed its own torque limit (so nothing arriving over the graph can
raise it); stop by itself (``safety.stop``: a controlled category-1 stop by default,
with gravity compensation) when commands stop coming, while an e-stop is latched, when
the hardware reports a fault, or once its own sensors see a joint outside its own
range or beyond its velocity limit (``safety.plant_position_lower_rad`` /
``_upper_rad`` / ``plant_velocity_limit_radps``, wider than the controller's, latched
until restart).

Resume policy: a watchdog stop ends when a fresh command arrives again (on the wall
clock it must answer a sample taken after the stop began, rehab_robot.robot_run); an
e-stop ends when it is reset; a limit or fault stop never ends.  An **outage hold**
(a node of the graph died: bringup's supervisor says so, ``~/hold``) is a stop caused
by a fault, so it does not end by itself when the restarted node commands again (IEC
60204-1): only a resume request (``~/resume``, the operator's console, or bringup's
automatic resume where ``safety.outage.auto_resume`` allows it) ends it, at rest.

Every backend gets this one guard; a backend only reads and writes its hardware.
"""
from __future__ import annotations

import math

import numpy as np

from rehab_config.schema import SafetyParams
from rehab_safety.limits import JointLimits, first_violation
from rehab_safety.stop import ControlledStop, GravityModel

__all__ = ['RobotGuard']


class RobotGuard:
    def __init__(self, params: SafetyParams, gravity: GravityModel):
        self.limit = np.asarray(params.torque_limit_nm, dtype=float)
        self._limit = tuple(float(v) for v in self.limit)
        self.timeout_ticks = params.command_timeout_ticks
        self.limits = JointLimits.ranged(params.plant_position_lower_rad,
                                         params.plant_position_upper_rad,
                                         params.plant_velocity_limit_radps)
        self.stop = ControlledStop(params.stop, params.torque_limit_nm, gravity)
        self.estop = False
        self.outage: str | None = None   # why the arm is held after an outage, or None
        self.limit_stop_reason: str | None = None
        self.clamped_commands = 0
        self.watchdog_ticks = 0
        self.estop_ticks = 0
        self.watchdog_trips = 0
        self.stopped_ticks = 0
        self.events: list[dict] = []     # {'t_s', 'kind', 'reason'}, in order
        self._was_stale = False
        self.stopping = False            # the last torque_to_apply was the robot's own

    def clamp(self, torque_nm: np.ndarray) -> np.ndarray:
        """Torque (2,) within +-limit; the same values as np.clip (NaN stays NaN), on
        floats: two numpy calls cost more than the rest of a tick's bookkeeping."""
        t0, t1 = float(torque_nm[0]), float(torque_nm[1])
        l0, l1 = self._limit
        c0, c1 = min(max(t0, -l0), l0), min(max(t1, -l1), l1)
        if c0 != t0 or c1 != t1:          # NaN counts too (NaN != NaN)
            self.clamped_commands += 1
        return np.array((c0, c1))

    def latch_stop(self, reason: str, t_s: float = math.nan,
                   kind: str = 'plant_limit_stop') -> None:
        """Latch the robot's own stop (a limit, a hardware fault, a second publisher,
        a deactivation); the first reason is kept."""
        if self.limit_stop_reason is None:
            self.limit_stop_reason = reason
            self.events.append({'t_s': t_s, 'kind': kind, 'reason': reason})

    def torque_to_apply(self, latest_nm: np.ndarray, ticks_since_command: int | None,
                        t_s: float, position_rad: np.ndarray,
                        velocity_radps: np.ndarray) -> np.ndarray:
        """Torque (2,) [N m] for this tick given the newest command and its age in ticks,
        and the arm's sensors.

        ``ticks_since_command`` None: no command yet; the robot holds the arm with its
        own stop (not counted as a watchdog trip: nothing has stopped coming).
        """
        if self.limit_stop_reason is None:
            reason = first_violation(position_rad, velocity_radps, self.limits, 'plant')
            if reason is not None:
                self.latch_stop(reason, t_s)
        awaiting = ticks_since_command is None
        stale = not awaiting and ticks_since_command > self.timeout_ticks
        if stale:
            self.watchdog_ticks += 1
            if not self._was_stale:
                self.watchdog_trips += 1
                self.events.append({'t_s': t_s, 'kind': 'command_watchdog',
                                    'reason': f'no fresh command for {ticks_since_command} '
                                              f'ticks'})
        self._was_stale = stale
        if self.estop:
            self.estop_ticks += 1
        self.stopping = bool(self.estop or self.outage or stale or awaiting
                             or self.limit_stop_reason)
        if not self.stopping:
            self.stop.release()
            return latest_nm
        self.stopped_ticks += not awaiting
        self.stop.engage(t_s)
        return self.stop.torque(t_s, position_rad, velocity_radps)

    def hold_outage(self, reason: str, t_s: float = math.nan) -> bool:
        """Hold the arm after an outage until :meth:`resume`; True if newly held."""
        if self.outage is not None:
            return False
        self.outage = reason
        self.events.append({'t_s': t_s, 'kind': 'outage_hold', 'reason': reason})
        return True

    def resume(self) -> str | None:
        """End the outage hold; the reason it had (None: it was not held)."""
        reason, self.outage = self.outage, None
        return reason

    def set_estop(self, engaged: bool, t_s: float = math.nan) -> None:
        if engaged and not self.estop:
            self.events.append({'t_s': t_s, 'kind': 'estop', 'reason': 'emergency stop'})
        self.estop = bool(engaged)
