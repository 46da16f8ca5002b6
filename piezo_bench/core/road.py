"""ISO 8608 road profiles (paper section 5.2, eq. 20-22; MODEL.md section 7).

Displacement PSD in the spatial frequency ``n`` [cycles/m] (eq. 20)::

    G_d(n) = S0 (n / n0)^-w,   n0 = 1 / (2 pi) cycles/m

For the ISO waviness ``w = 2`` the paper's first-order filter (eq. 22) reproduces it exactly
above the cut-off::

    x0' = -omega0 x0 + sigma w(t),  omega0 = 2 pi n_c v,  sigma^2 = 2 pi^2 G_r v,  G_r = S0 n0^2

with unit-intensity white noise ``w``. It is integrated exactly between samples (an AR(1)
recursion with the exact variance), so the sampled profile has the filter's spectrum at any
sample rate. For ``w != 2`` the spectrum is a non-negative sum of such first-order
sections with log-spaced corners, fitted to ``G_d`` over the band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal
from numpy.typing import NDArray

from .errors import ParameterError
from .params import RoadParams

__all__ = [
    'REFERENCE_SPATIAL_FREQUENCY',
    'iso8608_psd',
    'RoadFrame',
    'RoadGenerator',
    'ProfileRoad',
    'spatial_psd',
]

FloatArray = NDArray[np.float64]

#: ``n0`` [cycles/m].
REFERENCE_SPATIAL_FREQUENCY = 1.0 / (2.0 * np.pi)


def iso8608_psd(params: RoadParams, spatial_frequency: FloatArray) -> FloatArray:
    """``G_d(n) = S0 (n / n0)^-w`` [m^3] (eq. 20)."""
    n = np.asarray(spatial_frequency, dtype=np.float64)
    return params.roughness_s0_m3 * (n / REFERENCE_SPATIAL_FREQUENCY) ** (-params.waviness)


@dataclass
class RoadFrame:
    """Consecutive road samples: height ``x0`` [m] and rate [m/s].

    ``rate[i] = (x0[i] - x0[i-1]) / h`` is the slope of the piecewise-linear profile on the
    interval ending at sample ``i`` (0 at the very first sample): the velocity the plant
    integrates, so the pair is consistent.
    """

    start_index: int
    height: FloatArray
    rate: FloatArray


@dataclass(frozen=True)
class _Section:
    corner_rad_s: float
    sigma: float


def _sections(params: RoadParams) -> list[_Section]:
    """First-order sections whose summed spectrum is ``G_d(f / v) / v`` in time."""
    v = params.speed_m_per_s
    g_r = params.roughness_s0_m3 * REFERENCE_SPATIAL_FREQUENCY**2
    omega_c = 2.0 * np.pi * params.cutoff_cycles_per_m * v
    if params.waviness == 2.0:
        return [_Section(omega_c, float(np.sqrt(2.0 * np.pi**2 * g_r * v)))]
    # one-sided time PSD of a section: 2 sigma^2 / (omega^2 + omega_i^2)
    f_lo = params.cutoff_cycles_per_m * v
    f_hi = params.sample_rate_hz / 2.0
    corners = 2.0 * np.pi * np.geomspace(f_lo, f_hi, max(8, int(6 * np.log10(f_hi / f_lo))))
    f = np.geomspace(f_lo, f_hi, 400)
    target = (
        params.roughness_s0_m3
        * (f / v / REFERENCE_SPATIAL_FREQUENCY) ** (-params.waviness)
        / v
    )
    basis = 2.0 / ((2.0 * np.pi * f[:, None]) ** 2 + corners[None, :] ** 2)
    weights, _ = scipy.optimize.nnls(basis / target[:, None], np.ones_like(f))
    return [_Section(float(c), float(np.sqrt(s2))) for c, s2 in zip(corners, weights) if s2 > 0.0]


class RoadGenerator:
    """Seeded ISO 8608 profile, generated frame by frame with carried state.

    Frames of any length concatenate to exactly the samples of one long call with the same
    seed. The profile starts from its stationary distribution.
    """

    def __init__(self, params: RoadParams) -> None:
        self.params = params
        self.sample_period_s = 1.0 / params.sample_rate_hz
        self._rng = np.random.Generator(np.random.PCG64(params.seed))
        sections = _sections(params)
        h = self.sample_period_s
        self._decay = np.array([np.exp(-s.corner_rad_s * h) for s in sections])
        # exact AR(1) step noise: sigma^2 (1 - exp(-2 omega h)) / (2 omega)
        self._step_std = np.array(
            [s.sigma * np.sqrt(-np.expm1(-2.0 * s.corner_rad_s * h) / (2.0 * s.corner_rad_s)) for s in sections]
        )
        stationary_std = np.array([s.sigma / np.sqrt(2.0 * s.corner_rad_s) for s in sections])
        self._section_state = stationary_std * self._rng.standard_normal(len(sections))
        self._previous_height = float(np.sum(self._section_state))
        self._emitted = 0

    @property
    def samples_done(self) -> int:
        return self._emitted

    def generate(self, n_samples: int) -> RoadFrame:
        """The next ``n_samples`` samples of the profile."""
        if n_samples < 0:
            msg = f'n_samples must be >= 0, got {n_samples}'
            raise ParameterError(msg)
        n_sec = self._decay.size
        noise = self._rng.standard_normal((n_samples, n_sec))
        height = np.zeros(n_samples)
        start = self._emitted
        # the first sample of the run is the initial stationary state itself
        offset = 1 if start == 0 and n_samples > 0 else 0
        if offset:
            height[0] = self._previous_height
        for j in range(n_sec):
            x, _ = scipy.signal.lfilter(
                [self._step_std[j]],
                [1.0, -self._decay[j]],
                noise[offset:, j],
                zi=[self._decay[j] * self._section_state[j]],
            )
            if x.size:
                self._section_state[j] = x[-1]
                height[offset:] += x
        rate = np.empty(n_samples)
        if n_samples:
            rate[0] = 0.0 if start == 0 else (height[0] - self._previous_height) / self.sample_period_s
            rate[1:] = np.diff(height) / self.sample_period_s
            self._previous_height = float(height[-1])
        self._emitted += n_samples
        return RoadFrame(start_index=start, height=height, rate=rate)


class ProfileRoad:
    """A given road profile ``(time_s, height_m)``, resampled linearly to the bench rate."""

    def __init__(self, time_s: FloatArray, height_m: FloatArray, sample_rate_hz: float = 1000.0) -> None:
        t = np.asarray(time_s, dtype=np.float64)
        x = np.asarray(height_m, dtype=np.float64)
        if t.ndim != 1 or t.shape != x.shape or t.size < 2:
            msg = f'road profile needs matching 1-D time and height columns of >= 2 rows, got {t.shape} and {x.shape}'
            raise ParameterError(msg)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            msg = 'road profile contains non-finite values'
            raise ParameterError(msg)
        if np.any(np.diff(t) <= 0.0):
            row = int(np.flatnonzero(np.diff(t) <= 0.0)[0]) + 1
            msg = f'road profile time must increase strictly; it does not at row {row}'
            raise ParameterError(msg)
        self.sample_period_s = 1.0 / sample_rate_hz
        self._time = t - t[0]
        self._height = x
        self._emitted = 0
        self._previous_height = float(x[0])

    @property
    def duration_s(self) -> float:
        return float(self._time[-1])

    @property
    def samples_available(self) -> int:
        return int(np.floor(self.duration_s / self.sample_period_s + 1e-9)) + 1

    @property
    def samples_done(self) -> int:
        return self._emitted

    def generate(self, n_samples: int) -> RoadFrame:
        """The next ``n_samples`` samples; asking past the profile's end is an error."""
        start = self._emitted
        if start + n_samples > self.samples_available:
            msg = (
                f'road profile covers {self.duration_s:.3f} s ({self.samples_available} samples), '
                f'asked for sample {start + n_samples - 1}'
            )
            raise ParameterError(msg)
        t = (start + np.arange(n_samples)) * self.sample_period_s
        height = np.interp(t, self._time, self._height)
        rate = np.empty(n_samples)
        if n_samples:
            rate[0] = 0.0 if start == 0 else (height[0] - self._previous_height) / self.sample_period_s
            rate[1:] = np.diff(height) / self.sample_period_s
            self._previous_height = float(height[-1])
        self._emitted += n_samples
        return RoadFrame(start_index=start, height=height, rate=rate)


def spatial_psd(
    height_m: FloatArray, sample_rate_hz: float, speed_m_per_s: float, segment_m: float = 200.0
) -> tuple[FloatArray, FloatArray]:
    """Welch estimate of the one-sided displacement PSD over spatial frequency.

    Returns ``(n [cycles/m], G_d [m^3])``.
    """
    spacing_m = speed_m_per_s / sample_rate_hz
    nperseg = min(len(height_m), int(round(segment_m / spacing_m)))
    n, g = scipy.signal.welch(
        np.asarray(height_m, dtype=np.float64), fs=1.0 / spacing_m, nperseg=nperseg, detrend='linear'
    )
    return np.asarray(n), np.asarray(g)
