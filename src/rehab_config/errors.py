"""The configuration's named error."""
from __future__ import annotations

from rehab_msgs_py.errors import RehabError

__all__ = ['ConfigError']


class ConfigError(RehabError, ValueError):
    """A parameter file or parameter value is invalid; the message names the key."""
