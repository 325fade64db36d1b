"""Named exceptions shared by every rehab package."""
from __future__ import annotations

__all__ = ['RehabError', 'ShapeError', 'NonFiniteError', 'ConfigError']


class RehabError(Exception):
    """Base class of every error raised on purpose by the rehab stack."""


class ShapeError(RehabError, ValueError):
    """An array or message field has the wrong length or shape."""


class NonFiniteError(RehabError, ValueError):
    """An array or message field holds NaN or infinity."""


class ConfigError(RehabError, ValueError):
    """A parameter file or parameter value is invalid; the message names the key."""
