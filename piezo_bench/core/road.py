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
from numpy.typing import NDArray

from .errors import ParameterError, require_profile
from .iir import filter_df2t
from .linear import expm
from .params import RoadParams

__all__ = [
    'REFERENCE_SPATIAL_FREQUENCY',
    'ProfileRoad',
    'RoadFrame',
    'RoadGenerator',
    'iso8608_psd',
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


def _frame_with_rate(start: int, height: FloatArray, previous_height: float, h: float) -> RoadFrame:
    """The frame of ``height`` with the slopes of the intervals ending at each sample."""
    rate = np.empty(height.size)
    if height.size:
        rate[0] = 0.0 if start == 0 else (height[0] - previous_height) / h
        rate[1:] = np.diff(height) / h
    return RoadFrame(start_index=start, height=height, rate=rate)


@dataclass(frozen=True)
class _Section:
    corner_rad_s: float
    sigma: float


def _time_psd(params: RoadParams, f_hz: FloatArray) -> FloatArray:
    """One-sided time-domain PSD of the profile at speed ``v``: ``G_d(f / v) / v`` [m^2/Hz]."""
    v = params.speed_m_per_s
    return iso8608_psd(params, f_hz / v) / v


def _fit_sections(params: RoadParams, target: FloatArray, f_hz: FloatArray, f_lo: float, f_hi: float) -> list[_Section]:
    """Non-negative sum of first-order spectra ``2 sigma_i^2 / (omega^2 + omega_i^2)`` fitted to
    ``target`` in relative least squares, corners log-spaced over ``[f_lo, f_hi]``."""
    import scipy.optimize  # only roads with w != 2 need it

    count = max(8, int(6 * np.log10(f_hi / f_lo)))
    corners = 2.0 * np.pi * np.geomspace(f_lo, f_hi, count)
    basis = 2.0 / ((2.0 * np.pi * f_hz[:, None]) ** 2 + corners[None, :] ** 2) / target[:, None]
    scale = np.linalg.norm(basis, axis=0)  # unit columns: NNLS is badly conditioned otherwise
    scaled, _ = scipy.optimize.nnls(basis / scale, np.ones_like(f_hz), maxiter=50 * count)
    weights = scaled / scale
    return [_Section(float(c), float(np.sqrt(s2))) for c, s2 in zip(corners, weights, strict=True) if s2 > 0.0]


@dataclass(frozen=True)
class _ExactSection:
    """Exact discretisation of one section: ``y' = -omega_i y + sigma w``, optionally followed by
    the leaky integrator ``x' = -omega0 x + y``; the profile is the sum of ``x`` (or ``y``)."""

    decay: float  # exp(-omega_i h)
    integrator_decay: float  # exp(-omega0 h), used when integrated
    coupling: float  # x(h) from y(0)
    noise_cholesky: FloatArray  # (2, 2) lower factor of the step noise covariance
    stationary_cholesky: FloatArray  # (2, 2) lower factor of the stationary covariance


def _discretise_section(section: _Section, omega_c: float, h: float, integrated: bool) -> _ExactSection:
    if not integrated:
        var = section.sigma**2 * -np.expm1(-2.0 * section.corner_rad_s * h) / (2.0 * section.corner_rad_s)
        stationary = section.sigma**2 / (2.0 * section.corner_rad_s)
        return _ExactSection(
            decay=float(np.exp(-section.corner_rad_s * h)),
            integrator_decay=0.0,
            coupling=0.0,
            noise_cholesky=np.array([[np.sqrt(var), 0.0], [0.0, 0.0]]),
            stationary_cholesky=np.array([[np.sqrt(stationary), 0.0], [0.0, 0.0]]),
        )
    a = np.array([[-section.corner_rad_s, 0.0], [1.0, -omega_c]])
    g = np.array([[section.sigma], [0.0]])
    phi = expm(a * h)
    # Van Loan: expm([[-A, G G^T], [0, A^T]] h) -> Q = F22^T F12
    block = np.zeros((4, 4))
    block[:2, :2] = -a
    block[:2, 2:] = g @ g.T
    block[2:, 2:] = a.T
    expo = expm(block * h)
    q = expo[2:, 2:].T @ expo[:2, 2:]
    q = 0.5 * (q + q.T)
    # stationary covariance: P = Phi P Phi^T + Q, i.e. (I - Phi (x) Phi) vec(P) = vec(Q)
    p = np.linalg.solve(np.eye(4) - np.kron(phi, phi), q.reshape(4)).reshape(2, 2)
    return _ExactSection(
        decay=float(phi[0, 0]),
        integrator_decay=float(phi[1, 1]),
        coupling=float(phi[1, 0]),
        noise_cholesky=np.linalg.cholesky(q).astype(np.float64),
        stationary_cholesky=np.linalg.cholesky(0.5 * (p + p.T)).astype(np.float64),
    )


def _first_order(decay: float, previous: float, drive: FloatArray) -> FloatArray:
    """``y_k = decay * y_(k-1) + drive_k`` from ``y_(-1) = previous`` (an AR(1) section)."""
    y, _ = filter_df2t(np.array([1.0, 0.0]), np.array([1.0, -decay]), drive, np.array([decay * previous]))
    return y


class RoadGenerator:
    """Seeded ISO 8608 profile, generated frame by frame with carried state.

    Frames of any length concatenate to exactly the samples of one long call with the same
    seed; the profile starts from its stationary distribution. With ``w = 2`` it is the
    paper's filter (eq. 22). For ``w < 2`` it is a sum of first-order sections fitted to
    ``G_d``; for ``w > 2`` such a sum makes the road *rate* (spectrum ``n^-(w-2)``), which the
    same leaky integrator ``1 / (s + omega0)`` turns into the height. Every section is
    discretised exactly (no aliasing of the rough rate into the band).
    """

    def __init__(self, params: RoadParams) -> None:
        self.params = params
        self.sample_period_s = h = 1.0 / params.sample_rate_hz
        self._rng = np.random.Generator(np.random.PCG64(params.seed))
        v = params.speed_m_per_s
        omega_c = 2.0 * np.pi * params.cutoff_cycles_per_m * v
        g_r = params.roughness_s0_m3 * REFERENCE_SPATIAL_FREQUENCY**2
        f_lo, f_hi = params.cutoff_cycles_per_m * v, params.sample_rate_hz / 2.0
        f = np.geomspace(f_lo, f_hi, 400)
        integrated = params.waviness > 2.0
        if params.waviness == 2.0:
            # eq. 22: x0' = -omega0 x0 + sigma w,  sigma^2 = 2 pi^2 G_r v
            sections = [_Section(omega_c, float(np.sqrt(2.0 * np.pi**2 * g_r * v)))]
        elif integrated:
            rate_target = _time_psd(params, f) * ((2.0 * np.pi * f) ** 2 + omega_c**2)
            sections = _fit_sections(params, rate_target, f, f_lo, f_hi)
        else:
            sections = _fit_sections(params, _time_psd(params, f), f, f_lo, f_hi)
        self._integrated = integrated
        self._sections = [_discretise_section(sec, omega_c, h, integrated) for sec in sections]
        # state per section: [y, x]
        self._state = np.array([sec.stationary_cholesky @ self._rng.standard_normal(2) for sec in self._sections])
        self._previous_height = self._current_height()
        self._emitted = 0

    def _current_height(self) -> float:
        return float(np.sum(self._state[:, 1] if self._integrated else self._state[:, 0]))

    @property
    def samples_done(self) -> int:
        return self._emitted

    def generate(self, n_samples: int) -> RoadFrame:
        """The next ``n_samples`` samples of the profile."""
        if n_samples < 0:
            msg = f'n_samples must be >= 0, got {n_samples}'
            raise ParameterError(msg)
        start = self._emitted
        noise = self._rng.standard_normal((n_samples, len(self._sections), 2))
        height = np.zeros(n_samples)
        # the first sample of the run is the initial state itself
        offset = 1 if start == 0 and n_samples > 0 else 0
        if offset:
            height[0] = self._current_height()
        steps = n_samples - offset
        if steps > 0:
            for j, sec in enumerate(self._sections):
                e = noise[offset:, j, :]
                drive_y = sec.noise_cholesky[0, 0] * e[:, 0]
                y_prev = self._state[j, 0]
                # y_{k+1} = a y_k + n_y,k
                y = _first_order(sec.decay, y_prev, drive_y)
                if self._integrated:
                    y_start = np.concatenate([[y_prev], y[:-1]])  # y_k for each step k
                    drive_x = sec.coupling * y_start + sec.noise_cholesky[1] @ e.T
                    x = _first_order(sec.integrator_decay, float(self._state[j, 1]), drive_x)
                    height[offset:] += x
                    self._state[j, 1] = x[-1]
                else:
                    height[offset:] += y
                self._state[j, 0] = y[-1]
        frame = _frame_with_rate(start, height, self._previous_height, self.sample_period_s)
        if n_samples:
            self._previous_height = float(height[-1])
        self._emitted += n_samples
        return frame


class ProfileRoad:
    """A given road profile ``(time_s, height_m)``, resampled linearly to the bench rate."""

    def __init__(self, time_s: FloatArray, height_m: FloatArray, sample_rate_hz: float = 1000.0) -> None:
        t, x = require_profile('road', 'height', time_s, height_m)
        self.sample_period_s = 1.0 / sample_rate_hz
        self._time = t - t[0]
        self._height = x
        self._emitted = 0
        self._previous_height = float(x[0])

    @property
    def duration_s(self) -> float:
        return float(self._time[-1])

    def rewound(self) -> ProfileRoad:
        """A fresh cursor over the same profile, at its first sample."""
        return ProfileRoad(self._time, self._height, 1.0 / self.sample_period_s)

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
        frame = _frame_with_rate(start, height, self._previous_height, self.sample_period_s)
        if n_samples:
            self._previous_height = float(height[-1])
        self._emitted += n_samples
        return frame


def spatial_psd(
    height_m: FloatArray, sample_rate_hz: float, speed_m_per_s: float, segment_m: float = 200.0
) -> tuple[FloatArray, FloatArray]:
    """Welch estimate of the one-sided displacement PSD over spatial frequency.

    Returns ``(n [cycles/m], G_d [m^3])``.
    """
    import scipy.signal  # analysis only; the generator does not need it

    spacing_m = speed_m_per_s / sample_rate_hz
    nperseg = min(len(height_m), round(segment_m / spacing_m))
    n, g = scipy.signal.welch(
        np.asarray(height_m, dtype=np.float64), fs=1.0 / spacing_m, nperseg=nperseg, detrend='linear'
    )
    return np.asarray(n), np.asarray(g)
