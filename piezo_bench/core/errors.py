"""Error types of the numerical core."""

from __future__ import annotations

import math

__all__ = ['ParameterError', 'require_finite', 'require_non_negative', 'require_positive']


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
