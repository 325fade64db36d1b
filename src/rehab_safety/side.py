"""What a node's safety core offers the node base (no rclpy).

The robot side's :class:`rehab_robot.robot_run.RobotRun` and the controller's
:class:`rehab_controller.safety.SafetyMonitor` both implement it, so the e-stop
topic and reset service, the second-publisher reaction and the /diagnostics level
are wired once, in :class:`rehab_node_base.node.RehabNode`.
"""
from __future__ import annotations

from typing import Protocol

__all__ = ['SafetySide']


class SafetySide(Protocol):
    @property
    def speed_radps(self) -> float | None:
        """max |q'_i| of this side's newest measurement [rad/s]; None before one."""

    def engage_estop(self) -> bool:
        """Stop the arm until reset; True if it was not engaged before."""

    def reset_estop(self) -> bool:
        """Release the e-stop (the latch allowed it); True if it was engaged."""

    def second_publisher(self, reason: str, stop: bool) -> None:
        """A second publisher on a single-publisher topic: latch a stop, or only
        record the event (``safety.second_publisher_response``)."""

    def stop_status(self) -> str | None:
        """Why this side is stopping the arm (a /diagnostics ERROR), or None."""

    def watchdog_status(self) -> str | None:
        """A watchdog trip to report (a /diagnostics WARN), or None."""
