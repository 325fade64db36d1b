"""Plant/driver-side command handling: clamp, watchdog, e-stop.

This is what the actuator side of a real robot must do whatever the controller
sends: never exceed its own torque limit (so nothing arriving over the graph can
raise it), and apply zero torque when commands stop coming or an e-stop is latched.
"""
from __future__ import annotations

import numpy as np

from rehab_config.schema import SafetyParams

__all__ = ['CommandGuard']


class CommandGuard:
    """The actuator side's own torque limit, command watchdog and e-stop, counted."""

    def __init__(self, params: SafetyParams):
        """
        Parameters
        ----------
        params : SafetyParams
            ``torque_limit_nm`` (2,) [N m] and ``command_timeout_ticks``.
        """
        self.limit = np.asarray(params.torque_limit_nm, dtype=float)
        self.timeout_ticks = params.command_timeout_ticks
        self.estop = False
        self.clamped_commands = 0
        self.watchdog_ticks = 0
        self.estop_ticks = 0
        self.watchdog_trips = 0
        self._was_stale = False

    def clamp(self, torque_nm: np.ndarray) -> np.ndarray:
        """Clip a command to the torque limit, counting the clipped ones.

        Parameters
        ----------
        torque_nm : (2,) ndarray
            Commanded torque [N m].

        Returns
        -------
        (2,) ndarray
            The command within +-``torque_limit_nm`` [N m].
        """
        clamped = np.clip(torque_nm, -self.limit, self.limit)
        if np.any(clamped != torque_nm):
            self.clamped_commands += 1
        return clamped

    def torque_to_apply(self, latest_nm: np.ndarray, ticks_since_command: int) -> np.ndarray:
        """Torque for this tick given the newest command and its age.

        Parameters
        ----------
        latest_nm : (2,) ndarray
            Newest (clamped) command [N m].
        ticks_since_command : int
            Ticks since it arrived.

        Returns
        -------
        (2,) ndarray
            ``latest_nm``, or zeros [N m] while the e-stop is latched or the
            command is older than ``command_timeout_ticks``.
        """
        if self.estop:
            self.estop_ticks += 1
            return np.zeros(2)
        stale = ticks_since_command > self.timeout_ticks
        if stale:
            self.watchdog_ticks += 1
            self.watchdog_trips += not self._was_stale
            self._was_stale = True
            return np.zeros(2)
        self._was_stale = False
        return latest_nm
