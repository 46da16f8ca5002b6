"""Compiled inner loops (numba). Pure functions of arrays; every model builds on these.

The augmented state of a step is ``z = [s, u_known, v_h, du_known, dv_h]`` (see
`piezo_bench.core.linear`): ``ns`` plant states, ``nk`` known inputs with their slopes, and
the hysteresis voltage ``v_h`` as the last input, whose end-of-step value is the root of the
play-operator charge balance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ['play', 'play_response', 'play_sum', 'run_steps', 'solve_play_voltage', 'solve_play_voltage_into']


@njit(cache=True, inline='always')
def play(v: float, p: float, r: float) -> float:
    """The play operator's new output for input ``v`` from output ``p``, half-width ``r`` (eq. 11)."""
    if v - r > p:
        return v - r
    if v + r < p:
        return v + r
    return p


@njit(cache=True)
def play_sum(v: float, p: np.ndarray, r: np.ndarray, w: np.ndarray) -> float:
    """``sum_j w_j P_{r_j}[v]`` for one new input ``v`` from operator states ``p`` (eq. 10-11)."""
    total = 0.0
    for j in range(p.size):
        total += w[j] * play(v, p[j], r[j])
    return total


@njit(cache=True)
def solve_play_voltage(
    p: np.ndarray, r: np.ndarray, w: np.ndarray, slope: float, offset: float, v_prev: float
) -> float:
    """Solve ``sum_j w_j P_{r_j}[v] = offset + slope * v`` (see `solve_play_voltage_into`)."""
    return solve_play_voltage_into(p, r, w, slope, offset, v_prev, np.empty(2 * p.size), np.empty(2 * p.size))


@njit(cache=True)
def solve_play_voltage_into(
    p: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    slope: float,
    offset: float,
    v_prev: float,
    kinks: np.ndarray,
    g: np.ndarray,
) -> float:
    """Solve ``sum_j w_j P_{r_j}[v] = offset + slope * v`` for ``v`` (``slope <= 0``).

    The left side is monotone and piecewise linear in ``v`` with kinks at ``p_j +- r_j``, so
    ``g(v) = lhs - rhs`` is non-decreasing and its zero set is a point or an interval. An
    interval (every operator in its dead band and no current through the circuit) is
    resolved by keeping ``v`` as close to ``v_prev`` as the zero set allows. ``kinks`` and
    ``g`` are scratch arrays of length ``2 n``.
    """
    n = p.size
    tail = -slope
    for j in range(n):
        tail += w[j]
    if tail <= 0.0:
        return v_prev
    for j in range(n):
        kinks[2 * j] = p[j] - r[j]
        kinks[2 * j + 1] = p[j] + r[j]
    kinks.sort()
    for k in range(2 * n):
        g[k] = play_sum(kinks[k], p, r, w) - slope * kinks[k] - offset
    last = 2 * n - 1
    # lowest root
    if g[0] >= 0.0:
        lo = kinks[0] - g[0] / tail
    else:
        k = 1
        while k <= last and g[k] < 0.0:
            k += 1
        if k > last:
            lo = kinks[last] - g[last] / tail
        else:
            lo = kinks[k - 1] - g[k - 1] * (kinks[k] - kinks[k - 1]) / (g[k] - g[k - 1])
    # highest root
    if g[last] <= 0.0:
        hi = kinks[last] - g[last] / tail
    else:
        k = last - 1
        while k >= 0 and g[k] > 0.0:
            k -= 1
        hi = kinks[0] - g[0] / tail if k < 0 else kinks[k] - g[k] * (kinks[k + 1] - kinks[k]) / (g[k + 1] - g[k])
    if hi < lo or v_prev < lo:
        return float(lo)
    if v_prev > hi:
        return float(hi)
    return float(v_prev)


@njit(cache=True)
def play_response(v: np.ndarray, p: np.ndarray, r: np.ndarray, w: np.ndarray, out_q: np.ndarray) -> float:
    """Drive the play operators with the sequence ``v``; write ``q`` and return the dissipation.

    ``p`` is updated in place. The dissipated energy is ``sum_j r_j w_j sum |dp_j|`` [J]:
    the part of ``int v dq`` that is not stored as ``sum_j w_j p_j^2 / 2``.
    """
    dissipated = 0.0
    for i in range(v.size):
        total = 0.0
        for j in range(p.size):
            q = play(v[i], p[j], r[j])
            dissipated += r[j] * w[j] * abs(q - p[j])
            p[j] = q
            total += w[j] * q
        out_q[i] = total
    return dissipated


@njit(cache=True)
def run_steps(
    transition: np.ndarray,
    charge_row: np.ndarray,
    forms: np.ndarray,
    known: np.ndarray,
    state: np.ndarray,
    hyst_state: np.ndarray,
    play_state: np.ndarray,
    thresholds: np.ndarray,
    slopes: np.ndarray,
    substeps: int,
    step_s: float,
    has_hysteresis: bool,
    stored_diag: np.ndarray,
    out_states: np.ndarray,
    out_hyst: np.ndarray,
    out_energy: np.ndarray,
    out_dissipated: np.ndarray,
    out_stored: np.ndarray,
) -> None:
    """Advance ``known.shape[0] - 1`` sample intervals.

    ``known[i]`` are the known inputs at sample ``i`` (row 0: the current sample). ``state``
    (plant states), ``hyst_state`` (``[v_h, q_p]``) and ``play_state`` are updated in place.
    ``transition``, ``charge_row`` and ``forms`` are for one sub-step of ``step_s / substeps``.
    Row ``i`` of each output is the end of interval ``i``: states, ``[v_h, q_p]``, the exact
    energy integrals of ``forms`` and the hysteresis dissipation over the interval, and the
    stored energy ``sum_s stored_diag[s] state[s]^2 + sum_j w_j p_j^2 / 2`` at its end.
    """
    ns = state.size
    nk = known.shape[1]
    nz = transition.shape[1]
    nf = forms.shape[0]
    i_vh = ns + nk
    i_dvh = nz - 1
    sub_s = step_s / substeps
    z = np.zeros(nz)
    s_next = np.empty(ns)
    acc_forms = np.zeros(nf)
    kinks = np.empty(2 * play_state.size)
    g_scratch = np.empty(2 * play_state.size)
    vh = hyst_state[0]
    qp = hyst_state[1]
    for i in range(known.shape[0] - 1):
        for m in range(nf):
            out_energy[i, m] = 0.0
        dissipated = 0.0
        for sub in range(substeps):
            frac = sub / substeps
            for s in range(ns):
                z[s] = state[s]
            for k in range(nk):
                rate = (known[i + 1, k] - known[i, k]) / step_s
                z[ns + k] = known[i, k] + rate * frac * step_s
                z[ns + nk + 1 + k] = rate
            z[i_vh] = vh
            z[i_dvh] = 0.0
            q_base = 0.0
            for c in range(nz):
                q_base += charge_row[c] * z[c]
            if has_hysteresis:
                # charge balance at the end of the sub-step:
                # Q_PI(v_h1) = q_p + q_base + charge_row[dvh] * (v_h1 - v_h) / dt
                slope = charge_row[i_dvh] / sub_s
                vh_next = solve_play_voltage_into(
                    play_state, thresholds, slopes, slope, qp + q_base - slope * vh, vh, kinks, g_scratch
                )
                z[i_dvh] = (vh_next - vh) / sub_s
                total = 0.0
                for j in range(play_state.size):
                    q = play(vh_next, play_state[j], thresholds[j])
                    dissipated += thresholds[j] * slopes[j] * abs(q - play_state[j])
                    play_state[j] = q
                    total += slopes[j] * q
                qp = total
                vh = vh_next
            else:
                qp += q_base
            for s in range(ns):
                acc = 0.0
                for c in range(nz):
                    acc += transition[s, c] * z[c]
                s_next[s] = acc
            # energy integrals z^T W_m z (dense and branch-free: it vectorises)
            for m in range(nf):
                acc = 0.0
                for a in range(nz):
                    row = 0.0
                    for b in range(nz):
                        row += forms[m, a, b] * z[b]
                    acc += z[a] * row
                acc_forms[m] = acc
            for m in range(nf):
                out_energy[i, m] += acc_forms[m]
            for s in range(ns):
                state[s] = s_next[s]
        for s in range(ns):
            out_states[i, s] = state[s]
        out_hyst[i, 0] = vh
        out_hyst[i, 1] = qp
        out_dissipated[i] = dissipated
        stored = 0.0
        for s in range(ns):
            stored += stored_diag[s] * state[s] * state[s]
        for j in range(play_state.size):
            stored += 0.5 * slopes[j] * play_state[j] * play_state[j]
        out_stored[i] = stored
    hyst_state[0] = vh
    hyst_state[1] = qp
