"""Plant/driver-side command handling: clamp, own limits, watchdog, e-stop, own stop.

This is what the actuator side of a real robot must do whatever the controller
sends, and without it: never exceed its own torque limit (so nothing arriving over
the graph can raise it); stop by itself (``safety.stop``: a controlled category-1
stop by default, with its own gravity model) when commands stop coming, while an
e-stop is latched, or when its own sensors see a joint beyond its own position or
velocity limit (``safety.plant_position_limit_rad`` / ``plant_velocity_limit_radps``,
wider than the controller's, latched until restart).

Resume policy: a watchdog stop ends when a fresh command arrives again (the
controller is back in charge; on the wall clock it must answer a sample taken after
the stop began, rehab_plant.plant_run); an e-stop ends when it is reset; a limit stop
never ends.
"""
from __future__ import annotations

import math

import numpy as np

from rehab_config.schema import SafetyParams
from rehab_safety.stop import ControlledStop, GravityModel

__all__ = ['CommandGuard']


def _no_gravity(q: np.ndarray) -> np.ndarray:
    return np.zeros(2)


class CommandGuard:
    def __init__(self, params: SafetyParams, gravity: GravityModel = _no_gravity):
        self.limit = np.asarray(params.torque_limit_nm, dtype=float)
        self._limit = tuple(float(v) for v in self.limit)
        self.timeout_ticks = params.command_timeout_ticks
        self._q_limit = tuple(float(v) for v in params.plant_position_limit_rad)
        self._v_limit = tuple(float(v) for v in params.plant_velocity_limit_radps)
        self.stop = ControlledStop(params.stop, params.torque_limit_nm, gravity)
        self.estop = False
        self.limit_stop_reason: str | None = None
        self.clamped_commands = 0
        self.watchdog_ticks = 0
        self.estop_ticks = 0
        self.watchdog_trips = 0
        self.stopped_ticks = 0
        self.events: list[dict] = []     # {'t_s', 'kind', 'reason'}, in order
        self._was_stale = False
        self.stopping = False            # the last torque_to_apply was the plant's own

    def clamp(self, torque_nm: np.ndarray) -> np.ndarray:
        """Torque (2,) within +-limit; the same values as np.clip (NaN stays NaN), on
        floats: two numpy calls cost more than the rest of a plant tick's bookkeeping."""
        t0, t1 = float(torque_nm[0]), float(torque_nm[1])
        l0, l1 = self._limit
        c0, c1 = min(max(t0, -l0), l0), min(max(t1, -l1), l1)
        if c0 != t0 or c1 != t1:          # as before: NaN counts (NaN != NaN)
            self.clamped_commands += 1
        return np.array((c0, c1))

    def check_limits(self, position_rad: np.ndarray, velocity_radps: np.ndarray,
                     t_s: float = math.nan) -> str | None:
        """Latch the plant's own limit stop if a joint is beyond a limit."""
        if self.limit_stop_reason is None:
            for j in range(2):
                q, v = float(position_rad[j]), float(velocity_radps[j])
                if not abs(q) <= self._q_limit[j]:        # also catches NaN
                    self.limit_stop_reason = (f'plant: joint{j + 1} position {q:.3f} rad '
                                              f'beyond +-{self._q_limit[j]} rad')
                elif not abs(v) <= self._v_limit[j]:
                    self.limit_stop_reason = (f'plant: joint{j + 1} velocity {v:.3f} rad/s '
                                              f'beyond +-{self._v_limit[j]} rad/s')
                if self.limit_stop_reason is not None:
                    self.events.append({'t_s': t_s, 'kind': 'plant_limit_stop',
                                        'reason': self.limit_stop_reason})
                    break
        return self.limit_stop_reason

    def latch_stop(self, reason: str, t_s: float = math.nan) -> None:
        """Latch the plant's own stop for a reason found outside (a second publisher)."""
        if self.limit_stop_reason is None:
            self.limit_stop_reason = reason
            self.events.append({'t_s': t_s, 'kind': 'plant_limit_stop', 'reason': reason})

    def torque_to_apply(self, latest_nm: np.ndarray, ticks_since_command: int | None,
                        t_s: float = math.nan, position_rad: np.ndarray | None = None,
                        velocity_radps: np.ndarray | None = None) -> np.ndarray:
        """Torque (2,) [N m] for this tick given the newest command and its age in ticks.

        ``ticks_since_command`` None: no command yet; the plant holds the arm with its
        own stop (not counted as a watchdog trip: nothing has stopped coming).

        With the sensor state (``position_rad``, ``velocity_radps``) the plant checks
        its own limits and brakes with its own controlled stop; without it a stop can
        only cut the torque (category 0).
        """
        if position_rad is not None:
            self.check_limits(position_rad, velocity_radps, t_s)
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
        self.stopping = bool(self.estop or stale or awaiting or self.limit_stop_reason)
        if not self.stopping:
            self.stop.release()
            return latest_nm
        self.stopped_ticks += not awaiting
        if position_rad is None:
            return np.zeros(2)
        self.stop.engage(t_s)
        return self.stop.torque(t_s, position_rad, velocity_radps)

    def set_estop(self, engaged: bool, t_s: float = math.nan) -> None:
        if engaged and not self.estop:
            self.events.append({'t_s': t_s, 'kind': 'estop', 'reason': 'emergency stop'})
        self.estop = bool(engaged)
