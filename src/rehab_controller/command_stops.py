"""What the controller sends when it must not control: nothing (category 1: the
driver's command watchdog then stops the arm on its own sensors, the driver
contract) or 0 N m (category 0).  A stop the controller *decides* (the measurement in
doubt) also sends ``true`` on /rehab/estop, so the robot side stops at its next tick
instead of applying the last command until its watchdog fires."""
from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ['CommandStops']


class CommandStops:
    def __init__(self, cfg, safety, pub_cmd, wire, logger, dt_ns: int,
                 estop_sender: Callable[[], Callable[[], None]]):
        self.category = cfg.safety.stop.category
        # the e-stop's writer is made now, at configure: discovered long before a stop
        self._send_estop = estop_sender()
        self.timeout_ticks, self.ticks = cfg.safety.measurement_timeout_ticks, cfg.ticks
        self.safety, self.pub_cmd, self.logger, self.dt_ns = safety, pub_cmd, logger, dt_ns
        self.wire = wire
        self.handed_over = False

    def zero(self) -> None:
        """Category 0: 0 N m now (an e-stop, a deactivation); category 1: nothing, the
        next step (within a tick) sends the controlled stop, or the driver's stop."""
        if self.category == 0:
            self.pub_cmd.publish(self.wire.command_out((0.0, 0.0), None))

    def hand_over(self) -> None:
        """The measurement is in doubt: whatever we compute may be steered by a rogue
        sample, so we send nothing more (category 0: 0 N m); the driver's command
        watchdog then stops the arm on its own sensors, the authority from now on.  The
        e-stop tells the robot side at once: its watchdog would first apply our last
        command for its timeout (20 ticks), and that command may be a rogue's."""
        self.zero()
        if not self.handed_over:
            self.handed_over = True
            self._send_estop()
            self.logger.error(f'measurement in doubt ({self.safety.measurement_doubt}): no '
                              f'more commands; the driver stops the arm on its own sensors')

    def check_watchdog(self, last_tick: int) -> None:
        """No fresh measurement for measurement_timeout_ticks.

        Category 0: command 0 N m.  Category 1: without measurements we cannot brake,
        so we stop commanding; the driver's command watchdog then runs its own
        controlled stop on its own sensors.  Control resumes by itself once fresh
        measurements arrive (docs/guides/safety.md, "Re-entry after a watchdog stop").
        """
        # Within a timeout of the run's last tick the plant is ending (its last samples
        # may be lost as its process exits): silence then is the end, not a fault.
        if last_tick >= self.ticks - 1 - self.timeout_ticks:
            return
        stale = self.safety.check_measurement(time.monotonic_ns(), self.dt_ns)
        if stale is None:
            return
        if stale[1]:
            self.logger.error(f'no fresh measurement for {stale[0]} ticks: ' + (
                'commanding 0 N m' if self.category == 0
                else 'no more commands; the driver stops the arm'))
        self.zero()
