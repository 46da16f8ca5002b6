"""Force-controlled excitation of the universal test machine (paper section 4.1; MODEL.md section 3).

- Step: ``F_step`` held for 5 s, then released for 5 s (one cycle = 10 s).
- Sine between the pre-load and ``F_max``: ``F(t) = F_min + (F_max - F_min) (1 - cos 2 pi f t) / 2``.
- Profile: an arbitrary recorded force, resampled linearly to the bench rate.

Forces are sampled at the bench rate and held first-order between samples, so the step
rises within one sample period (1 ms at 1 kHz), fast against the RC time of the leads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError, require_finite, require_non_negative, require_positive, require_profile

__all__ = ['Excitation', 'ProfileExcitation', 'SineExcitation', 'StepExcitation']

FloatArray = NDArray[np.float64]

#: Largest compressive force the bench accepts from the UTM [N] (the load cell's range).
MAX_FORCE_N = 25e3


def _check_force(name: str, value: float) -> None:
    require_finite(name, value)
    if not 0.0 <= value <= MAX_FORCE_N:
        msg = f'{name} must lie in [0, {MAX_FORCE_N:g}] N (compression only), got {value!r}'
        raise ParameterError(msg)


@dataclass(frozen=True)
class StepExcitation:
    """Periodic step: ``force_n`` for ``hold_s``, then 0 N for ``release_s``.

    The run starts unloaded: the force rises in the first sample interval of each cycle
    and falls ``hold_s`` later, so a cycle ``[c T, (c + 1) T]`` holds one load and one unload.
    """

    force_n: float = 1000.0
    hold_s: float = 5.0
    release_s: float = 5.0

    def __post_init__(self) -> None:
        _check_force('force_n', self.force_n)
        require_positive('hold_s', self.hold_s)
        require_positive('release_s', self.release_s)

    @property
    def period_s(self) -> float:
        return self.hold_s + self.release_s

    def force(self, time_s: FloatArray) -> FloatArray:
        phase = np.mod(np.asarray(time_s, dtype=np.float64), self.period_s)
        on = (phase > 1e-9) & (phase <= self.hold_s + 1e-9)
        return np.where(on, self.force_n, 0.0)


@dataclass(frozen=True)
class SineExcitation:
    """Sine between ``min_force_n`` (pre-load) and ``max_force_n`` at ``frequency_hz``."""

    max_force_n: float = 1000.0
    frequency_hz: float = 2.0
    min_force_n: float = 100.0

    def __post_init__(self) -> None:
        _check_force('max_force_n', self.max_force_n)
        _check_force('min_force_n', self.min_force_n)
        require_positive('frequency_hz', self.frequency_hz)
        if self.min_force_n > self.max_force_n:
            msg = f'min_force_n ({self.min_force_n!r}) must not exceed max_force_n ({self.max_force_n!r})'
            raise ParameterError(msg)

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    def force(self, time_s: FloatArray) -> FloatArray:
        t = np.asarray(time_s, dtype=np.float64)
        swing = self.max_force_n - self.min_force_n
        return self.min_force_n + swing * (1.0 - np.cos(2.0 * np.pi * self.frequency_hz * t)) / 2.0


@dataclass(frozen=True)
class ProfileExcitation:
    """A recorded force ``(time_s, force_n)``; ``period_s`` if it repeats, else ``None``."""

    time_s: tuple[float, ...]
    force_n: tuple[float, ...]
    period_s: float | None = None

    def __post_init__(self) -> None:
        t, f = require_profile('force', 'force', self.time_s, self.force_n)
        if np.any(np.abs(f) > MAX_FORCE_N):
            msg = f'force profile exceeds the load cell range of {MAX_FORCE_N:g} N'
            raise ParameterError(msg)
        if self.period_s is not None:
            require_positive('period_s', self.period_s)
        require_non_negative('profile start time', float(t[0]))

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    def force(self, time_s: FloatArray) -> FloatArray:
        t = np.asarray(time_s, dtype=np.float64)
        if t.size and t[-1] > self.duration_s + 1e-9:
            msg = f'force profile covers {self.duration_s:.3f} s, asked for t = {t[-1]:.3f} s'
            raise ParameterError(msg)
        times = np.asarray(self.time_s) - self.time_s[0]
        return np.asarray(np.interp(t, times, np.asarray(self.force_n)))


Excitation = StepExcitation | SineExcitation | ProfileExcitation
