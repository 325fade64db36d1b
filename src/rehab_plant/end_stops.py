"""Mechanical end stops of the simulated arm: a stiff, damped contact beyond the range.

Beyond ``upper_rad`` (or below ``lower_rad``) a joint feels

    tau_c = -K (q - q_stop) - B q'      (clipped so that it only pushes, never pulls)

a spring-damper contact (Kelvin-Voigt with the sticking removed).  Inside the range
tau_c is exactly 0 and the plain dynamics are called with the same arguments, so a
run that never touches a stop is bit for bit the run without end stops.
"""
from __future__ import annotations

from rehab_config.schema import EndStopParams, RobotParams
from rehab_plant.dynamics import TwoLinkArm

__all__ = ['ArmWithEndStops', 'contact_torque', 'make_arm']


def contact_torque(q: float, v: float, lower: float, upper: float, k: float,
                   b: float) -> float:
    """Contact torque of one joint [N m]; 0.0 inside [lower, upper]."""
    if q > upper:
        return min(0.0, -k * (q - upper) - b * v)
    if q < lower:
        return max(0.0, -k * (q - lower) - b * v)
    return 0.0


class ArmWithEndStops(TwoLinkArm):
    """The two-link arm with joint range limits (plain floats: evaluated 4x per RK4)."""

    def __init__(self, robot: RobotParams, stops: EndStopParams):
        super().__init__(robot)
        self.stops = stops
        self._j1 = (float(stops.lower_rad[0]), float(stops.upper_rad[0]),
                    float(stops.stiffness_nm_per_rad[0]), float(stops.damping_nms_per_rad[0]))
        self._j2 = (float(stops.lower_rad[1]), float(stops.upper_rad[1]),
                    float(stops.stiffness_nm_per_rad[1]), float(stops.damping_nms_per_rad[1]))
        (self._lo1, self._hi1), (self._lo2, self._hi2) = self._j1[:2], self._j2[:2]
        self.contact_evaluations = 0     # RK4 stages evaluated in contact (for reports)

    def acceleration(self, q1: float, q2: float, dq1: float, dq2: float,
                     tau1: float, tau2: float, f1: float, f2: float) -> tuple[float, float]:
        if self._lo1 <= q1 <= self._hi1 and self._lo2 <= q2 <= self._hi2:
            # inside the range (the usual case): no contact, the plain dynamics; one
            # comparison chain instead of two contact_torque calls (NaN goes below)
            return TwoLinkArm.acceleration(self, q1, q2, dq1, dq2, tau1, tau2, f1, f2)
        c1 = contact_torque(q1, dq1, *self._j1)
        c2 = contact_torque(q2, dq2, *self._j2)
        if c1 != 0.0 or c2 != 0.0:
            self.contact_evaluations += 1
            tau1, tau2 = tau1 + c1, tau2 + c2
        return super().acceleration(q1, q2, dq1, dq2, tau1, tau2, f1, f2)


def make_arm(robot: RobotParams, stops: EndStopParams) -> TwoLinkArm:
    """The arm of ``robot``, with its end stops when they are enabled."""
    return ArmWithEndStops(robot, stops) if stops.enabled else TwoLinkArm(robot)
