"""Shape and finiteness checks used at every boundary (config, messages, cores).

Each check raises a named error that says what was expected and what arrived,
e.g. ``ShapeError: joint_states.position: expected 2 values, got 3``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from rehab_msgs_py.errors import NonFiniteError, ShapeError

__all__ = ['as_vector', 'as_finite_vector', 'check_finite']


def as_vector(value: Any, length: int, name: str) -> np.ndarray:
    """Return ``value`` as a float64 array of shape ``(length,)``.

    Raises
    ------
    ShapeError
        If ``value`` is not one-dimensional with exactly ``length`` entries.
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ShapeError(f'{name}: expected {length} numbers, got {value!r} ({err})') from None
    if array.ndim != 1 or array.shape[0] != length:
        raise ShapeError(f'{name}: expected {length} values, got shape {array.shape}')
    return array


def check_finite(array: np.ndarray, name: str) -> np.ndarray:
    """Return ``array`` unchanged if every entry is finite, else raise NonFiniteError."""
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f'{name}: expected finite values, got {array.tolist()}')
    return array


def as_finite_vector(value: Any, length: int, name: str) -> np.ndarray:
    """:func:`as_vector` followed by :func:`check_finite`."""
    return check_finite(as_vector(value, length, name), name)
