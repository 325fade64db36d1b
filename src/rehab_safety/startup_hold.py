"""The start-up hold of a driver (wall clock): the arm held until its controller is in control.

Until the first command that has *caught up* (one answering a sample at most half of
``command_timeout_ticks`` old) the driver holds the arm with its own stop, as a brake
does until its controller is active: the first messages of a new graph come late while
their paths warm up, and that is no fault.  Half, not the whole timeout: a first answer
just inside the timeout comes from a controller still working off its warm-up, and
releasing on it left the watchdog one tick of margin.

A start that really fails is still a command-watchdog trip: no caught-up command within
``command_timeout_ticks`` of the first command's arrival, or, with
``startup_timeout_ticks``, no command at all within that many ticks of the start.

The robot side's (rehab_robot.robot_run), for every backend; pure logic on tick
counts.
"""
from __future__ import annotations

__all__ = ['StartupHold']


class StartupHold:
    """What the command watchdog sees of each tick's command age (:meth:`watched_age`)."""

    def __init__(self, command_timeout_ticks: int, startup_timeout_ticks: int | None = None):
        """
        Parameters
        ----------
        command_timeout_ticks : int
            The watchdog's timeout [ticks].
        startup_timeout_ticks : int, optional
            No command at all by this tick is a failed start; None: the hold lasts until
            the first command.
        """
        self.timeout_ticks = command_timeout_ticks
        self.startup_timeout_ticks = startup_timeout_ticks
        self.in_control = False                   # a caught-up command has been applied
        self.first_command_tick: int | None = None    # tick the first command arrived
        self.held_ticks = 0                       # ticks held before the first caught-up one

    def command_arrived(self, tick: int) -> None:
        """A command arrived during ``tick`` (only the first one counts)."""
        if self.first_command_tick is None:
            self.first_command_tick = tick

    def watched_age(self, k: int, age: int | None) -> int | None:
        """The age [ticks] the watchdog is to see at tick ``k``: the held command's
        ``age`` (None before the first command) once in control; during the hold None
        (held, no fault) until the start has failed, then the ticks waited."""
        if not self.in_control and age is not None and age <= self.timeout_ticks // 2:
            self.in_control = True
        watched = age if self.in_control else self._wait(k)
        self.held_ticks += watched is None
        return watched

    def _wait(self, k: int) -> int | None:
        if self.first_command_tick is None:
            if self.startup_timeout_ticks is None or k <= self.startup_timeout_ticks:
                return None
            return k
        waited = k - self.first_command_tick
        return None if waited <= self.timeout_ticks else waited

    def report(self) -> dict:
        return {'startup_hold_ticks': self.held_ticks,
                'first_command_tick': self.first_command_tick}
