"""Mechanical end stops of the simulated arm: a stiff, damped contact beyond the range.

Beyond ``upper_rad`` (or below ``lower_rad``) a joint feels

    tau_c = -K (q - q_stop) - B q'      (clipped so that it only pushes, never pulls)

a spring-damper contact (Kelvin-Voigt with the sticking removed).  Inside the range
tau_c is exactly 0 and the plain dynamics are called with the same arguments, so a
run that never touches a stop is bit for bit the run without end stops.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rehab_config.schema import EndStopParams, RobotParams
from rehab_plant.dynamics import FLOATS, Ops, TwoLinkArm

__all__ = ['ArmWithEndStops', 'contact_torque', 'make_arm']

_OUT_OF_REACH = (-1e300, 1e300, 0.0, 0.0)      # the stops of a run without end stops


def contact_torque(ops: Ops, q, v, lower, upper, k, b):
    """Contact torque of one joint [N m], elementwise; 0.0 inside [lower, upper]."""
    return ops.where(q > upper, ops.minimum(0.0, -k * (q - upper) - b * v),
                     ops.where(q < lower, ops.maximum(0.0, -k * (q - lower) - b * v), 0.0))


def _joint(stops: EndStopParams, j: int) -> tuple[float, float, float, float]:
    if not stops.enabled:
        return _OUT_OF_REACH
    return (float(stops.lower_rad[j]), float(stops.upper_rad[j]),
            float(stops.stiffness_nm_per_rad[j]), float(stops.damping_nms_per_rad[j]))


class ArmWithEndStops(TwoLinkArm):
    """The two-link arm with joint range limits (floats, or (B,) arrays: :meth:`stacked`)."""

    def __init__(self, robot: RobotParams | None, stops: EndStopParams | None = None,
                 constants=None, ops: Ops = FLOATS, joints=None):
        super().__init__(robot, constants, ops)
        #: (lower [rad], upper [rad], stiffness [N m/rad], damping [N m s/rad]) per joint
        self.joint_stops = joints if joints is not None else (_joint(stops, 0),
                                                              _joint(stops, 1))
        self._j1, self._j2 = self.joint_stops
        self._range = (*self._j1[:2], *self._j2[:2])   # (lower 1, upper 1, lower 2, upper 2)
        self.contact_evaluations = 0     # RK4 stages evaluated in contact (for reports)

    @classmethod
    def stacked(cls, arms: Sequence[TwoLinkArm]) -> ArmWithEndStops:
        """B arms (with or without stops) as one, on (B,) arrays."""
        joints = tuple(tuple(np.array(column) for column in zip(
            *(getattr(a, 'joint_stops', (_OUT_OF_REACH,) * 2)[j] for a in arms), strict=True))
            for j in range(2))
        return super().stacked(arms, joints=joints)

    def _contact_torques(self, q1, q2, dq1, dq2, tau1, tau2):
        # TwoLinkArm.acceleration asks only beyond the range (the usual case: plain dynamics)
        ops = self.ops
        c1 = contact_torque(ops, q1, dq1, *self._j1)
        c2 = contact_torque(ops, q2, dq2, *self._j2)
        if ops.any((c1 != 0.0) | (c2 != 0.0)):
            self.contact_evaluations += 1
            return tau1 + c1, tau2 + c2
        return tau1, tau2


def make_arm(robot: RobotParams, stops: EndStopParams) -> TwoLinkArm:
    """The arm of ``robot``, with its end stops when they are enabled."""
    return ArmWithEndStops(robot, stops) if stops.enabled else TwoLinkArm(robot)
