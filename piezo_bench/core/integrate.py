"""Composite Simpson's rule (the paper's energy integrals), without importing scipy.integrate."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['simpson_integral']


def simpson_integral(values: NDArray[np.float64], sample_period_s: float) -> float:
    """Composite Simpson's rule over equally spaced samples.

    An odd number of intervals ends with the last interval integrated on the parabola
    through the last three samples (Cartwright's correction, as ``scipy.integrate.simpson``).
    """
    y = np.asarray(values, dtype=np.float64)
    h = float(sample_period_s)
    n = y.size
    if n < 2:
        return 0.0
    if n == 2:
        return 0.5 * h * float(y[0] + y[1])
    intervals = n - 1
    last = n if intervals % 2 == 0 else n - 1
    core = y[:last]
    total = h / 3.0 * float(core[0] + core[-1] + 4.0 * core[1:-1:2].sum() + 2.0 * core[2:-1:2].sum())
    if intervals % 2:
        total += h * float(5.0 * y[-1] + 8.0 * y[-2] - y[-3]) / 12.0
    return total
