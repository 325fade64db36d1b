"""The state-limit check: one function for the controller, the robot side and the batch.

A joint is beyond its limits when its position leaves [lower, upper] or its speed
exceeds the velocity limit; a NaN position or velocity is beyond too (the side a
fault must fail to).  The same expression runs on floats (one run) and on arrays of
B runs (the batch), elementwise: no branch on the argument's type.
"""
from __future__ import annotations

from typing import NamedTuple

__all__ = ['JointLimits', 'beyond_limits', 'first_violation']


class JointLimits(NamedTuple):
    """Per joint: ``lower``/``upper`` position [rad] and ``velocity`` |q'| [rad/s];
    each a pair (joint 1, joint 2) of floats, or of (B,) arrays in the batch."""

    lower: tuple
    upper: tuple
    velocity: tuple

    @classmethod
    def symmetric(cls, position_rad, velocity_radps) -> JointLimits:
        """|q_i| <= position_rad[i], |q'_i| <= velocity_radps[i]."""
        p1, p2 = (float(v) for v in position_rad)
        return cls((-p1, -p2), (p1, p2), tuple(float(v) for v in velocity_radps))

    @classmethod
    def ranged(cls, lower_rad, upper_rad, velocity_radps) -> JointLimits:
        return cls(tuple(float(v) for v in lower_rad), tuple(float(v) for v in upper_rad),
                   tuple(float(v) for v in velocity_radps))

    @classmethod
    def stacked(cls, limits) -> JointLimits:
        """B runs' limits as one, each entry a (B,) array (element b of ``limits[b]``)."""
        import numpy as np  # only the batch stacks: the robot side's floats need no numpy
        return cls(*(tuple(np.array([lim[f][j] for lim in limits], dtype=float)
                           for j in range(2)) for f in range(3)))


def beyond_limits(q1, q2, v1, v2, limits: JointLimits):
    """Whether some joint is beyond its limits (NaN included): a bool for floats, a
    bool array for arrays of B runs."""
    (lo1, lo2), (hi1, hi2), (vm1, vm2) = limits
    # not within every limit: a NaN fails each comparison, so it is beyond too; ``^ True``
    # negates a bool and a bool array alike (it runs every tick of every run)
    return ((lo1 <= q1) & (q1 <= hi1) & (lo2 <= q2) & (q2 <= hi2)
            & (abs(v1) <= vm1) & (abs(v2) <= vm2)) ^ True


def first_violation(position_rad, velocity_radps, limits: JointLimits,
                    who: str) -> str | None:
    """The first limit passed, named (joint 1 first, position before velocity), or
    None.  ``position_rad``, ``velocity_radps``: (2,) of one run; ``who`` starts the
    reason ('plant', 'controller')."""
    for j in range(2):
        q, v = float(position_rad[j]), float(velocity_radps[j])
        lo, hi, vm = limits.lower[j], limits.upper[j], limits.velocity[j]
        if not lo <= q <= hi:
            return f'{who}: joint{j + 1} position {q:.3f} rad beyond [{lo}, {hi}] rad'
        if not abs(v) <= vm:
            return f'{who}: joint{j + 1} velocity {v:.3f} rad/s beyond +-{vm} rad/s'
    return None
