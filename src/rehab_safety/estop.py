"""Who may release an emergency stop, and when (no rclpy).

Engaging is easy and open: ``true`` on /rehab/estop from anyone, at any time.
Releasing is a deliberate act:

* only through the reset service of each side (``/controller/reset_estop``,
  ``/plant/reset_estop``, std_srvs/Trigger), never by ``false`` on the topic.  A
  Bool carries no sender, and the EventsExecutor gives callbacks no publisher id, so
  "only the source that engaged it" cannot be checked on the topic: a ``false`` from
  anyone (a second publisher toggling at 500 Hz included) is refused, counted
  (``estop_topic_resets_refused``, on /diagnostics and in the summary's
  ``safety.estop_resets_refused``) and logged (:meth:`EstopLatch.topic_false`);
* only while the arm is at rest (every |q'_i| <= safety.stop.rest_velocity_radps on
  that side's own measurement), so a reset cannot hand a moving arm back to the law.

On a real network SROS2 would add what a topic cannot: access control per topic and
service (only the operator console's key may publish /rehab/estop or call the reset
services), authenticated and encrypted messages, so a rogue process could neither
engage nor release.  This stack does not configure it (the PyPI wheels bring no
``ros2 security`` CLI).
"""
from __future__ import annotations

__all__ = ['EstopLatch']


class EstopLatch:
    def __init__(self, rest_velocity_radps: float):
        self.rest_velocity_radps = float(rest_velocity_radps)
        self.engaged = False
        self.engagements = 0
        self.resets = 0
        self.refused_topic_resets = 0
        self.refused_resets = 0

    def engage(self) -> bool:
        newly = not self.engaged
        self.engaged = True
        self.engagements += newly
        return newly

    def topic_false(self) -> str:
        """``false`` arrived on the topic: refused (counted); the reason to log."""
        self.refused_topic_resets += self.engaged
        return ('refused: an e-stop is released only through the reset service, while '
                'the arm is at rest (false on /rehab/estop is ignored)')

    def request_reset(self, speed_radps: float | None) -> tuple[bool, str]:
        """Reset service: (released?, message).  ``speed_radps`` = max |q'_i| now, None
        if unknown (no measurement yet)."""
        if not self.engaged:
            return True, 'not engaged'
        if speed_radps is None or not speed_radps <= self.rest_velocity_radps:
            self.refused_resets += 1
            shown = 'unknown' if speed_radps is None else f'{speed_radps:.3f} rad/s'
            return False, (f'refused: the arm is not at rest (max |dq| {shown} > '
                           f'{self.rest_velocity_radps} rad/s)')
        self.engaged = False
        self.resets += 1
        return True, 'released: the arm was at rest'
