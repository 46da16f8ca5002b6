"""Recursive filters without scipy.signal: the DAQ's Butterworth low-pass, the road's AR(1).

The same arithmetic as ``scipy.signal.butter``, ``lfilter_zi`` and ``lfilter``, written out
so that neither the DAQ node nor the in-process engine imports scipy.signal (~0.9 s of CPU
at start-up). Frames of a node (100 samples) run through a plain loop; long arrays (the
in-process engine's whole run) through the same loop compiled (`piezo_bench.core.kernels`).
Both perform scipy's ``lfilter``'s operations in its order: all three give the same bits,
and a test holds them to it, so a run filtered frame by frame equals the one-shot run exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ['butterworth_lowpass', 'filter_df2t', 'frequency_response', 'step_steady_state']

FloatArray = NDArray[np.float64]

#: From this many samples on the compiled loop is worth loading the kernels (a node never needs it).
COMPILED_FROM_SAMPLES = 2000


def butterworth_lowpass(order: int, cutoff_hz: float, sample_rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """``(b, a)`` of the digital Butterworth low-pass: analog prototype, pre-warped, bilinear."""
    m = np.arange(-order + 1, order, 2)
    prototype_poles = -np.exp(1j * np.pi * m / (2 * order))  # unit circle, left half-plane
    warped = 2.0 * sample_rate_hz * math.tan(math.pi * cutoff_hz / sample_rate_hz)
    poles = warped * prototype_poles
    gain = warped**order
    fs2 = 2.0 * sample_rate_hz
    digital_poles = (fs2 + poles) / (fs2 - poles)  # bilinear transform s -> 2 fs (z - 1) / (z + 1)
    digital_gain = gain * np.real(1.0 / np.prod(fs2 - poles))
    b = digital_gain * np.poly(-np.ones(order))  # every zero at z = -1 (the Nyquist frequency)
    a = np.real(np.poly(digital_poles))
    return np.asarray(np.real(b), dtype=np.float64), np.asarray(a, dtype=np.float64)


def step_steady_state(b: FloatArray, a: FloatArray) -> FloatArray:
    """Filter state after a unit input held forever (``scipy.signal.lfilter_zi``)."""
    b = np.asarray(b, dtype=np.float64) / a[0]
    a = np.asarray(a, dtype=np.float64) / a[0]
    n = a.size - 1
    companion = np.zeros((n, n))
    companion[0] = -a[1:]
    companion[1:, :-1] += np.eye(n - 1)
    i_minus_a = np.eye(n) - companion.T
    return np.asarray(np.linalg.solve(i_minus_a, b[1:] - a[1:] * b[0]), dtype=np.float64)


def frequency_response(b: FloatArray, a: FloatArray, frequency_hz: FloatArray, sample_rate_hz: float) -> FloatArray:
    """Complex response ``B(z) / A(z)`` at ``z = exp(j 2 pi f / fs)``."""
    z_inv = np.exp(-2j * np.pi * np.asarray(frequency_hz, dtype=np.float64) / sample_rate_hz)
    return np.asarray(np.polyval(b[::-1], z_inv) / np.polyval(a[::-1], z_inv))


def filter_df2t(b: FloatArray, a: FloatArray, x: FloatArray, state: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Filter ``x`` from ``state``; return the output and the new state (``a[0]`` must be 1)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size >= COMPILED_FROM_SAMPLES:
        from .kernels import filter_df2t as compiled

        y, new_state = compiled(
            np.ascontiguousarray(b, dtype=np.float64),
            np.ascontiguousarray(a, dtype=np.float64),
            np.ascontiguousarray(x),
            np.ascontiguousarray(state, dtype=np.float64),
        )
        return np.asarray(y, dtype=np.float64), np.asarray(new_state, dtype=np.float64)
    if b.size == 4 and a.size == 4:
        return _third_order(b, a, x, state)
    return _any_order(b, a, x, state)


def _third_order(b: FloatArray, a: FloatArray, x: FloatArray, state: FloatArray) -> tuple[FloatArray, FloatArray]:
    # the lab's filter (MODEL.md section 4), unrolled: several times faster than _any_order
    b0, b1, b2, b3 = b.tolist()
    _, a1, a2, a3 = a.tolist()
    z0, z1, z2 = state.tolist()
    out = [0.0] * x.size
    for k, xn in enumerate(x.tolist()):
        yn = z0 + b0 * xn
        z0 = z1 + xn * b1 - yn * a1
        z1 = z2 + xn * b2 - yn * a2
        z2 = xn * b3 - yn * a3
        out[k] = yn
    return np.array(out), np.array([z0, z1, z2])


def _any_order(b: FloatArray, a: FloatArray, x: FloatArray, state: FloatArray) -> tuple[FloatArray, FloatArray]:
    b0, rest_b, rest_a = float(b[0]), b[1:].tolist(), a[1:].tolist()
    z = state.tolist()
    last = len(z) - 1
    out = [0.0] * x.size
    for k, xn in enumerate(x.tolist()):
        yn = z[0] + b0 * xn
        for n in range(last):
            z[n] = z[n + 1] + xn * rest_b[n] - yn * rest_a[n]
        z[last] = xn * rest_b[last] - yn * rest_a[last]
        out[k] = yn
    return np.array(out), np.array(z)
