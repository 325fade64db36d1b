"""Named exceptions shared by every rehab package."""
from __future__ import annotations

__all__ = ['RehabError', 'ShapeError', 'NonFiniteError', 'UnknownJointError', 'StampError',
           'MalformedMessageError', 'ImplausibleSampleError']


class RehabError(Exception):
    """Base class of every error raised on purpose by the rehab stack."""


class ShapeError(RehabError, ValueError):
    """An array or message field has the wrong length or shape."""


class NonFiniteError(RehabError, ValueError):
    """An array or message field holds NaN or infinity."""


class UnknownJointError(ShapeError):
    """A JointState names joints other than joint1, joint2."""


class MalformedMessageError(ShapeError):
    """A message's CDR bytes cannot be deserialized as its topic's type (garbage)."""


class StampError(RehabError, ValueError):
    """A sample stamp is not newer than the last one, or too far from our clock."""


class ImplausibleSampleError(RehabError, ValueError):
    """A position sample jumps further from the last accepted one than the arm can move
    (rehab_safety.plausibility): finite, but no measurement of this arm."""
