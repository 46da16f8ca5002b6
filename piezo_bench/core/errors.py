"""Error types of the numerical core."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['ParameterError', 'require_finite', 'require_non_negative', 'require_positive', 'require_profile']


class ParameterError(ValueError):
    """A model parameter is out of its physical range; the message names it and its value."""


def require_finite(name: str, value: float) -> None:
    """Raise `ParameterError` unless ``value`` is a finite real number."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        msg = f'{name} must be a finite number, got {value!r}'
        raise ParameterError(msg)


def require_positive(name: str, value: float) -> None:
    """Raise `ParameterError` unless ``value`` is finite and > 0."""
    require_finite(name, value)
    if value <= 0.0:
        msg = f'{name} must be > 0, got {value!r}'
        raise ParameterError(msg)


def require_non_negative(name: str, value: float) -> None:
    """Raise `ParameterError` unless ``value`` is finite and >= 0."""
    require_finite(name, value)
    if value < 0.0:
        msg = f'{name} must be >= 0, got {value!r}'
        raise ParameterError(msg)


def require_profile(
    kind: str, quantity: str, time_s: Any, values: Any
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A sampled profile as float arrays: matching 1-D time and ``quantity`` columns of >= 2
    finite rows, time strictly increasing; else `ParameterError` naming the ``kind`` of profile."""
    t = np.asarray(time_s, dtype=np.float64)
    x = np.asarray(values, dtype=np.float64)
    if t.ndim != 1 or t.shape != x.shape or t.size < 2:
        msg = f'{kind} profile needs matching 1-D time and {quantity} columns of >= 2 rows, got {t.shape} and {x.shape}'
        raise ParameterError(msg)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        msg = f'{kind} profile contains non-finite values'
        raise ParameterError(msg)
    if np.any(np.diff(t) <= 0.0):
        row = int(np.flatnonzero(np.diff(t) <= 0.0)[0]) + 1
        msg = f'{kind} profile time must increase strictly; it does not at row {row}'
        raise ParameterError(msg)
    return t, x
