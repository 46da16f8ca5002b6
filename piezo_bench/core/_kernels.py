"""Compiled inner loops (numba's sources). Pure functions of arrays; every model builds on these.

Import them from `piezo_bench.core.kernels`, which loads these ahead-of-time compiled when
the install built them, and compiles them with numba at first use otherwise.

The augmented state of a step is ``z = [s, u_known, v_h, du_known, dv_h]`` (see
`piezo_bench.core.linear`): ``ns`` plant states, ``nk`` known inputs with their slopes, and
the hysteresis voltage ``v_h`` as the last input, whose end-of-step value is the root of the
play-operator charge balance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit

from ._circuit_codes import (
    ACTION_BROWNOUT,
    ACTION_BURST,
    ACTION_DUMP,
    ACTION_DUMP_CONDUCTING_NEG,
    ACTION_DUMP_CONDUCTING_POS,
    ACTION_NONE,
    ACTION_TRANSFER,
    CC_BATTERY,
    CC_BURST_J,
    CC_EFFICIENCY,
    CC_INDUCTANCE,
    CC_KIND,
    CC_MIN_SWING,
    CC_STORAGE_F,
    CC_SUPPLY,
    KIND_BRIDGE,
    KIND_SSHI_PARALLEL,
    KIND_SSHI_SERIES,
    PIECE_BITS,
    PIECE_MULTIPLES,
)

_Function = TypeVar('_Function', bound=Callable[..., Any])


def _without_refcounts(function: _Function) -> _Function:
    """``njit(cache=True)`` without numba's reference counting of arrays (its option ``_nrt``,
    which its type stubs do not know): for a loop whose arrays all belong to its caller."""
    options: dict[str, Any] = {'cache': True, '_nrt': False}
    return cast(_Function, njit(**options)(function))


__all__ = [
    'filter_df2t',
    'play',
    'play_response',
    'play_sum',
    'run_circuit_steps',
    'run_steps',
    'solve_play_voltage',
    'solve_play_voltage_into',
]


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


@njit(cache=True, inline='always')  # the stepping kernels inline it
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
    for k in range(1, 2 * n):  # in place, by insertion: a handful of kinks, mostly in order
        x = kinks[k]
        i = k - 1
        while i >= 0 and kinks[i] > x:
            kinks[i + 1] = kinks[i]
            i -= 1
        kinks[i + 1] = x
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
    n_kinks = 2 * play_state.size
    _steps(
        transition, charge_row, forms, known, state, hyst_state, play_state, thresholds, slopes, substeps, step_s,
        has_hysteresis, stored_diag, out_states, out_hyst, out_energy, out_dissipated, out_stored,
        np.zeros(transition.shape[1]), np.empty(state.size), np.zeros(forms.shape[0]), np.empty(n_kinks),
        np.empty(n_kinks),
    )  # fmt: skip


# The loops of the kernels are compiled without numba's reference counting:
# every array they touch is their caller's, allocated before the loop. With it, each inlined
# helper's array arguments cost an atomic increment and decrement per call, which numba's
# pruning does not remove in these loops: a third of the circuit kernel's time under perf.
@_without_refcounts
def _steps(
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
    z: np.ndarray,
    s_next: np.ndarray,
    acc_forms: np.ndarray,
    kinks: np.ndarray,
    g_scratch: np.ndarray,
) -> None:
    """`run_steps`' loop, with its scratch arrays."""
    ns = state.size
    nk = known.shape[1]
    nz = transition.shape[1]
    nf = forms.shape[0]
    i_vh = ns + nk
    i_dvh = nz - 1
    sub_s = step_s / substeps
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


# --- interface circuits (MODEL.md section 8): piecewise-linear modes, events located exactly ---
#
# A circuit model has modes (diodes off / conducting, inductor ring); in each the plant and
# the circuit are one linear FOH system over ``z = [s, (supply), i_L, V_s, u_known, 1, v_h,
# du_known, 0, dv_h]`` (the sensor node's supply state, 1 while it runs, with that DC load
# only). ``phi_t[t, l]`` and ``charge[t, l]`` are the exact transition (transposed:
# ``phi_t[t, l, c]`` is its column ``c``) and terminal-charge row of table ``t`` (a mode's, see
# `run_circuit_steps`) over ``H / 2^l`` (``H`` one sub-step), ``forms[t, p]`` its energy forms
# over piece ``p`` (`_circuit_codes.PIECE_BITS`: up to 15 blocks of one base-16 digit).
# A mode's guards are rows over ``z``; a guard is crossed where its value becomes > 0, which
# is located to ``H / 2^L`` by bisection on these binary steps, and the step restarts there
# in the next mode. Guard actions: >= 0 the next mode; ACTION_TRANSFER (SECE: the inductor's
# energy goes to storage, then mode 0); ACTION_DUMP (a ring's end: the switch takes what is left
# in the inductor, then mode 0, or 1 / 2 with the bridge conducting); ACTION_BURST (the sensor
# node wakes, and runs if it had browned out); ACTION_BROWNOUT (its storage is empty: it stops
# drawing, its supply state ``z[constants[CC_SUPPLY]]`` at 0).

#: Where v_h is solved (beside a parallel ring: modes 5-8), after the bridge closes (or the
#: sensor drains the storage under it) the segments start at ``H / 2^REFINE_LEVEL`` and double
#: every REFINE_SEGMENTS segments, up to the mode's own length: the transient decays as
#: ``exp(-t / (2 R_on C_F))``, 7 us. (Where v_h is a state the step is exact.) Measured when
#: every mode solved v_h (session 15), the stack's balance of the parallel SSHI at 1, 2 and 4
#: segments a level: 20 s of road E into the sensor
#: node (45 wakes a second, each a 0.3 V drop of ``V_s`` under the conducting bridge) 1.1e-4,
#: 4.3e-5, 2.7e-5; road E at 100 km/h into a 1 V battery (the road moves ``v_p`` past the clamp
#: during a ring, and the bridge closes on it when the ring ends) 2.3e-4 at 2, 7.9e-5 at 4;
#: no time measurable on a class C road.
REFINE_LEVEL = 14
REFINE_SEGMENTS = 4
#: Events one sub-step may hold before its guards are ignored for its rest (until a ring ends,
#: when the count starts anew): a diode at the edge of conduction whose current the hysteresis
#: element's dead band holds at zero can otherwise switch on and off at every tick (seen on
#: roads, a few sub-steps a minute). So can the bridge beside a parallel ring where the element
#: blocks (all of the ring's current into the bridge): the element's voltage, linear in each
#: segment, overshoots the bridge's edge by a fraction of a millivolt one way and then the
#: other (at the ends of rings on rough roads into low batteries, a few percent of them). Past
#: the count a ring's end is still watched, and beside a parallel ring the bridge's blocking
#: too, though only a millivolt inside its clamp (guard slot PAST_COUNT_BLOCK_GUARD of modes
#: 5-8, ``circuits.HELD_BRIDGE_TOLERANCE_V``) in place of its own edge (the slot before it):
#: it never carries more than that over ``2 R_on`` backwards, and it cannot start again.
MAX_EVENTS_PER_SUBSTEP = 64
PAST_COUNT_BLOCK_GUARD = 2
#: The actions that end a ring.
RING_ENDS = (ACTION_DUMP, ACTION_TRANSFER, ACTION_DUMP_CONDUCTING_POS, ACTION_DUMP_CONDUCTING_NEG)
#: The walk's scratch ``hyst`` (see `_crossed`): 0 solve on, 1-6 the segment's v_h, q_p, walk
#: slope, walked time, charge and its sensitivity, 7 the bridge's blocking rule (`_preferred_vh`),
#: 8 the index of v_h in z, 9 v_h's direction where it is a state (else 0), 10 its next kink,
#: 11 the mode blocks the element (`_solve_vh`), 12 v_h at the segment's start (`_reversed`).
HYST_SLOTS = 13
#: An operator within this of the edge of its dead band moves with ``v_h`` [V] (`_engaged`): the
#: edge is where the last update put it, ``v_h -+ r_j`` in floating point.
ENGAGED_TOLERANCE_V = 1e-9


@njit(cache=True, inline='always')
def _dot(row: np.ndarray, z: np.ndarray) -> float:
    acc = 0.0
    for c in range(z.size):
        acc += row[c] * z[c]
    return acc


# Rows of tables are read in place by index, and arrays copied element by element: no views
# or temporaries in the loops, which run without reference counting (see `_steps`).
@njit(cache=True, inline='always')
def _copy(src: np.ndarray, dst: np.ndarray) -> None:
    """``dst[:] = src``, element by element (see above)."""
    for a in range(src.size):
        dst[a] = src[a]


@njit(cache=True, inline='always')
def _fill(dst: np.ndarray, value: float) -> None:
    for a in range(dst.size):
        dst[a] = value


@njit(cache=True, inline='always')
def _dot2(table: np.ndarray, i: int, z: np.ndarray) -> float:
    """``table[i] . z``."""
    acc = 0.0
    for c in range(z.size):
        acc += table[i, c] * z[c]
    return acc


@njit(cache=True, inline='always')
def _dot3(table: np.ndarray, i: int, j: int, z: np.ndarray) -> float:
    """``table[i, j] . z``."""
    acc = 0.0
    for c in range(z.size):
        acc += table[i, j, c] * z[c]
    return acc


@njit(cache=True, inline='always')
def _first_crossed(guards: np.ndarray, actions: np.ndarray, m: int, z: np.ndarray, n_check: int, skip: int) -> int:
    """Index of the first of the first ``n_check`` guards of mode ``m``, ``skip`` passed over, that
    is > 0 at ``z``, else -1."""
    for g in range(n_check):
        if g != skip and actions[m, g] != ACTION_NONE and _dot3(guards, m, g, z) > 0.0:
            return g
    return -1


@njit(cache=True, inline='always')
def _propagate(
    phi_t: np.ndarray, t: int, lv: int, z: np.ndarray, z_out: np.ndarray, ns: int, dt: float, i_vh: int
) -> None:
    """``z_out = phi_t[t, lv]^T z``: one exact block of table ``t`` at level ``lv``, ``dt`` long.

    Only the ``ns`` plant rows are multiplied out: the inputs' rows are first-order holds,
    ``u + dt du`` for the known inputs and ``v_h`` and ``du`` for their slopes. The columns
    are added one by one, so the ``ns`` sums are independent (they vectorise) and each is
    added in the order of ``z``, as a row's dot product would be: the same bits. In a table
    with the element's voltage as a state (``i_vh >= 0``, see `_circuit_steps`) its row is
    multiplied out too."""
    nz = z.size
    for a in range(ns):
        z_out[a] = 0.0
    for b in range(nz):
        zb = z[b]
        for a in range(ns):
            z_out[a] += phi_t[t, lv, b, a] * zb
    held = (nz - ns) // 2  # the known inputs and v_h
    for k in range(ns, ns + held):
        z_out[k] = z[k] + dt * z[k + held]
        z_out[k + held] = z[k + held]
    if i_vh >= 0:
        acc = 0.0
        for b in range(nz):
            acc += phi_t[t, lv, b, i_vh] * z[b]
        z_out[i_vh] = acc


@njit(cache=True, inline='always')
def _flush_energies(
    forms: np.ndarray, active: np.ndarray, gram: np.ndarray, key: np.ndarray, out: np.ndarray, row: int
) -> None:
    """Add to ``out[row]`` the energies of the pieces gathered (see `_gather_energies`).

    Each flow's ``W_f : gram`` (or, for one piece, ``W_f z``) is summed down the columns first,
    into ``gram``'s scratch row: the columns are independent sums, which vectorise (one
    running total would be a chain of dependent additions, which numba's floating point,
    without fastmath, cannot reorder). The loops run over whole rows from 0, where numba's
    indices need no wrap-around for negative values (a row from its diagonal needs it at
    every element, and does not vectorise)."""
    count = key[2]
    if count == 0:
        return
    m, pc = key[0], key[1]
    nz = gram.shape[1]
    columns, first = nz, nz + 1  # the scratch row, the first piece's z
    for f in range(forms.shape[2]):
        if not active[m, f]:
            continue
        for b in range(nz):
            gram[columns, b] = 0.0
        total = 0.0
        if count == 1:  # z^T W_f z, the rows of z's zeros left out
            for a in range(nz):
                za = gram[first, a]
                if za == 0.0:
                    continue
                for b in range(nz):
                    gram[columns, b] += forms[m, pc, f, a, b] * za
            for b in range(nz):
                total += gram[columns, b] * gram[first, b]
        else:
            for a in range(nz):
                for b in range(nz):
                    gram[columns, b] += forms[m, pc, f, a, b] * gram[a, b]
            for b in range(nz):
                total += gram[columns, b]
        out[row, f] += total
    if count > 1:
        for a in range(nz):
            for b in range(nz):
                gram[a, b] = 0.0
    key[2] = 0


@njit(cache=True, inline='always')
def _accumulate(
    charge: np.ndarray, m: int, lv: int, z: np.ndarray, e: np.ndarray, track: bool, acc: np.ndarray
) -> None:
    """Account into ``acc`` the terminal charge of the block of table ``m`` at level ``lv`` that
    starts at ``z`` (``acc[-4]``) and, when ``track``, that charge's sensitivity to ``dv_h``
    (``acc[-3]``; the last two are the sensor's wakes and the events)."""
    nq = acc.size - 4
    acc[nq] += _dot3(charge, m, lv, z)
    if track:
        acc[nq + 1] += _dot3(charge, m, lv, e)


@njit(cache=True, inline='always')
def _piece_of_level(levels: int, lv: int) -> int:
    """The piece (see `_circuit_codes.PIECE_BITS`) of one block at level ``lv`` of ``levels``."""
    bit = levels - lv
    return (bit // PIECE_BITS) * PIECE_MULTIPLES + (1 << (bit % PIECE_BITS)) - 1


@njit(cache=True, inline='always')
def _gather_energies(
    forms: np.ndarray,
    active: np.ndarray,
    m: int,
    pc: int,
    z: np.ndarray,
    gram: np.ndarray,
    key: np.ndarray,
    out: np.ndarray,
    row: int,
) -> None:
    """Gather the energies of piece ``pc`` of table ``m`` from ``z`` (into ``out[row]``, in time).

    A piece's energy in flow ``f`` is ``z^T W_f z`` (``W_f = forms[m, pc, f]``), so the pieces
    of one table and length are summed as ``sum_f W_f : sum_k z_k z_k^T``: ``gram`` gathers the
    second sum (see `_flush_energies` for why the whole of it) for the ``key[2]`` pieces of
    ``key = [m, pc, count]``, and `_flush_energies` applies the forms once, when the table or
    piece changes and at the end of every sample interval. A piece alone under its key (most
    of an event's, and the one block of most intervals) is kept as its ``z`` in ``gram``'s
    last row and taken as ``z^T W_f z`` (the row before is the flush's scratch). ``active[m,
    f]``: flow ``f`` is not identically zero in table ``m``.
    """
    if key[2] != 0 and (key[0] != m or key[1] != pc):
        _flush_energies(forms, active, gram, key, out, row)
    key[0] = m
    key[1] = pc
    nz = z.size
    first = nz + 1
    if key[2] == 0:
        for a in range(nz):
            gram[first, a] = z[a]
        key[2] = 1
        return
    for a in range(nz):  # (the rows of z's zeros left out)
        if key[2] == 1:
            za = gram[first, a]
            if za != 0.0:
                for b in range(nz):
                    gram[a, b] += za * gram[first, b]
        za = z[a]
        if za != 0.0:
            for b in range(nz):
                gram[a, b] += za * z[b]
    key[2] += 1


@njit(cache=True, inline='always')
def _end_piece(
    forms: np.ndarray,
    active: np.ndarray,
    m: int,
    piece: np.ndarray,
    piece_z: np.ndarray,
    gram: np.ndarray,
    key: np.ndarray,
    out: np.ndarray,
    row: int,
) -> None:
    """Gather the piece a walk has open (``piece = [digit, blocks]``, from ``piece_z``), if any."""
    if piece[1] > 0:
        _gather_energies(forms, active, m, piece[0] * PIECE_MULTIPLES + piece[1] - 1, piece_z, gram, key, out, row)
        piece[1] = 0


@njit(cache=True, inline='always')
def _add_to_piece(
    forms: np.ndarray,
    active: np.ndarray,
    m: int,
    bit: int,
    z: np.ndarray,
    piece: np.ndarray,
    piece_z: np.ndarray,
    gram: np.ndarray,
    key: np.ndarray,
    out: np.ndarray,
    row: int,
) -> None:
    """A walk of table ``m`` takes a block of ``2^bit`` ticks from ``z``: into the open piece if it
    has the same digit and room, else the open piece is gathered and this block opens one."""
    digit = bit // PIECE_BITS
    blocks = 1 << (bit % PIECE_BITS)
    if piece[1] > 0 and piece[0] == digit and piece[1] + blocks <= PIECE_MULTIPLES:
        piece[1] += blocks
        return
    _end_piece(forms, active, m, piece, piece_z, gram, key, out, row)
    piece[0] = digit
    piece[1] = blocks
    _copy(z, piece_z)


@njit(cache=True, inline='always')
def _apply_action(
    action: int, z: np.ndarray, e: np.ndarray, acc: np.ndarray, constants: np.ndarray, i_l: int, i_vs: int, nf: int
) -> int:
    """Apply a guard's action at the event instant; return the next mode."""
    if action >= 0:
        return action
    if action in (ACTION_DUMP, ACTION_DUMP_CONDUCTING_POS, ACTION_DUMP_CONDUCTING_NEG):
        acc[5] += 0.5 * constants[CC_INDUCTANCE] * z[i_l] * z[i_l]
        z[i_l] = 0.0
        e[i_l] = 0.0
        if action == ACTION_DUMP_CONDUCTING_POS:
            return 1
        if action == ACTION_DUMP_CONDUCTING_NEG:
            return 2
        return 0
    if action == ACTION_TRANSFER:  # SECE: 1/2 L i^2 into storage at eta_c, the rest lost in the converter
        e_l = 0.5 * constants[CC_INDUCTANCE] * z[i_l] * z[i_l]
        won = constants[CC_EFFICIENCY] * e_l
        acc[5] += e_l - won  # switch / conversion loss
        if constants[CC_BATTERY] > 0.0:
            acc[3] += won  # charged into the battery
        else:
            v_old = z[i_vs]
            v_new = math.sqrt(v_old * v_old + 2.0 * won / constants[CC_STORAGE_F])
            z[i_vs] = v_new
            if v_new > 0.0:
                e[i_vs] *= v_old / v_new
        z[i_l] = 0.0
        e[i_l] = 0.0
        return 0
    i_supply = int(constants[CC_SUPPLY])
    if action == ACTION_BROWNOUT:  # C_s is empty: the sensor node stops drawing its quiescent current
        z[i_supply] = 0.0
        e[i_supply] = 0.0
        return -1
    # ACTION_BURST: the sensor node wakes (running again if it had browned out) and spends
    # E_burst from C_s
    z[i_supply] = 1.0
    e[i_supply] = 0.0
    v_old = z[i_vs]
    v_new = math.sqrt(max(v_old * v_old - 2.0 * constants[CC_BURST_J] / constants[CC_STORAGE_F], 0.0))
    z[i_vs] = v_new
    if v_new > 0.0:
        e[i_vs] *= v_old / v_new
    acc[3] += constants[CC_BURST_J]
    acc[nf + 2] += 1.0
    return -1  # stay in the mode


@njit(cache=True, inline='always')
def _preferred_vh(hyst: np.ndarray, rows: np.ndarray, mode: int, z_end: np.ndarray, vh: float) -> float:
    """The ``v_h`` to keep where the charge balance leaves it free (the element in its dead band).

    With the leads blocked (mode 0 of a bridge) no current flows while ``abs(v_p) <= V_s + 2 V_D``,
    so the hysteresis voltage is whatever keeps the bridge blocking: the nearest to its last
    value such that ``abs(v_t - v_h) <= V_s + 2 V_D`` at ``z_end``. The bridge then starts to
    conduct only once the element cannot follow (its operators at their edges), instead of
    chattering between a blocked bridge and a conducting one whose current the dead band holds
    at zero. Elsewhere: the last value.
    """
    if mode != 0 or hyst[7] == 0.0:
        return vh
    vt = _dot2(rows, 0, z_end) + z_end[int(hyst[8])]
    c = _dot2(rows, 1, z_end)
    return float(min(max(vh, vt - c), vt + c))


@njit(cache=True, inline='always')
def _solve_vh(
    play_state: np.ndarray,
    thresholds: np.ndarray,
    slopes: np.ndarray,
    slope: float,
    offset: float,
    pref: float,
    kinks: np.ndarray,
    g_scratch: np.ndarray,
    blocked: bool,
) -> float:
    """`solve_play_voltage_into`, or where the mode passes no current through the element
    (``blocked``: the bridge blocking) the point nearest ``pref`` of the operators' common dead
    band, which is that zero set exactly (the root search would read it from the charge at its
    kinks, where one rounding of a play operator can shrink it to an edge)."""
    if not blocked:
        return solve_play_voltage_into(play_state, thresholds, slopes, slope, offset, pref, kinks, g_scratch)
    lo, hi = -math.inf, math.inf
    for j in range(play_state.size):
        if slopes[j] > 0.0:
            lo = max(lo, play_state[j] - thresholds[j])
            hi = min(hi, play_state[j] + thresholds[j])
    return float(min(max(pref, lo), hi))


@njit(cache=True, inline='always')
def _engaged(play_state: np.ndarray, thresholds: np.ndarray, slopes: np.ndarray, vh: float, d: int) -> int:
    """The operators that move with ``v_h`` going ``d`` (+1 up, -1 down) from ``vh``, as a bit mask:
    those of weight > 0 at the edge of their dead band on that side (within ENGAGED_TOLERANCE_V).

    Play operators driven alike from the same state are 1-Lipschitz in their thresholds
    (``|p_i - p_j| <= |r_i - r_j|``), so the edge of a wider one is never nearer: the operators
    engage in the order of their thresholds, and the mask is every operator up to the widest
    engaged one (the tables are built for those masks only).
    """
    widest = -1.0
    if d == 0:
        return 0
    for j in range(play_state.size):
        if slopes[j] > 0.0 and d * (vh - play_state[j]) >= thresholds[j] - ENGAGED_TOLERANCE_V:
            widest = max(widest, thresholds[j])
    mask = 0
    for j in range(play_state.size):
        if slopes[j] > 0.0 and thresholds[j] <= widest:
            mask |= 1 << j
    return mask


@njit(cache=True, inline='always')
def _next_kink(play_state: np.ndarray, thresholds: np.ndarray, slopes: np.ndarray, mask: int, d: int) -> float:
    """Where ``v_h`` going ``d`` next engages an operator outside ``mask`` (``d * inf`` if none)."""
    kink = d * math.inf
    for j in range(play_state.size):
        if slopes[j] > 0.0 and not (mask >> j) & 1:
            edge = play_state[j] + d * thresholds[j]
            if d * (edge - kink) < 0.0:
                kink = edge
    return kink


@njit(cache=True, inline='always')
def _kinked(hyst: np.ndarray, z: np.ndarray) -> bool:
    """Has ``v_h`` (a state here: ``hyst[9]`` its direction, 0 where it is not) passed its next
    kink ``hyst[10]`` at ``z``?"""
    d = hyst[9]
    return bool(d != 0.0 and d * (z[int(hyst[8])] - hyst[10]) > 0.0)


@njit(cache=True, inline='always')
def _reversed(hyst: np.ndarray, z: np.ndarray) -> bool:
    """Has ``v_h`` (a state here) come back behind where the segment started: has the current
    through the element turned against the mode's sign inside a block (a ring's or the bridge's
    end missed between two block ends, seen on roads with weak rings)?"""
    d = hyst[9]
    return bool(d != 0.0 and d * (z[int(hyst[8])] - hyst[12]) < 0.0)


@njit(cache=True, inline='always')
def _event_at(
    guards: np.ndarray, actions: np.ndarray, m: int, z: np.ndarray, n_check: int, skip: int, hyst: np.ndarray
) -> bool:
    """Does anything end the segment at ``z``: a guard of mode ``m`` (`_first_crossed`), or, where
    ``v_h`` is a state, its next kink (`_kinked`) or its turning back (`_reversed`)?"""
    return _first_crossed(guards, actions, m, z, n_check, skip) >= 0 or _kinked(hyst, z) or _reversed(hyst, z)


@njit(cache=True, inline='always')
def _crossed(
    guards: np.ndarray,
    actions: np.ndarray,
    m: int,
    zb: np.ndarray,
    eb: np.ndarray,
    hyst: np.ndarray,
    rows: np.ndarray,
    play_state: np.ndarray,
    thresholds: np.ndarray,
    slopes: np.ndarray,
    kinks: np.ndarray,
    g_scratch: np.ndarray,
    ztmp: np.ndarray,
    n_check: int,
    skip: int,
) -> bool:
    """Is a guard of mode ``m`` crossed at the end ``zb`` of a walk, with ``v_h`` solved for it?

    ``hyst``: ``[on, v_h at the segment's start, q_p there, the walk's dv_h, walked time,
    the walk's charge, its sensitivity to dv_h, ...]``, ``hyst[11]`` the mode's blocking
    (`_solve_vh`). With hysteresis the state the walk
    reached is corrected to the ``v_h`` slope whose charge balance holds over the walked
    time (the walk is linear in that slope: ``z + (dv - dv_walk) e``), so that an event is
    located where it is in the solution the step then computes, and is never undone by it.
    ``rows``: the ``v_p`` and ``V_s + 2 V_D`` rows (see `_preferred_vh`). Where ``v_h`` is a
    state, its next kink counts as a guard (`_kinked`), and so does its turning back (`_reversed`).
    """
    if hyst[0] == 0.0:
        return _event_at(guards, actions, m, zb, n_check, skip, hyst)
    vh, qp, dv_walk, walked_s, q, qe = hyst[1], hyst[2], hyst[3], hyst[4], hyst[5], hyst[6]
    slope = qe / walked_s
    pref = _preferred_vh(hyst, rows, m, zb, vh)
    v1 = _solve_vh(
        play_state,
        thresholds,
        slopes,
        slope,
        qp + q - dv_walk * qe - slope * vh,
        pref,
        kinks,
        g_scratch,
        hyst[11] != 0.0,
    )
    shift = (v1 - vh) / walked_s - dv_walk
    for a in range(zb.size):
        ztmp[a] = zb[a] + shift * eb[a]
    return _first_crossed(guards, actions, m, ztmp, n_check, skip) >= 0


@njit(cache=True)
def run_circuit_steps(
    phi_t: np.ndarray,
    charge: np.ndarray,
    forms: np.ndarray,
    active: np.ndarray,
    guards: np.ndarray,
    actions: np.ndarray,
    scan_level: np.ndarray,
    table_of: np.ndarray,
    element_dir: np.ndarray,
    constants: np.ndarray,
    force_row: np.ndarray,
    voltage_row: np.ndarray,
    clamp_row: np.ndarray,
    known: np.ndarray,
    state: np.ndarray,
    hyst_state: np.ndarray,
    play_state: np.ndarray,
    thresholds: np.ndarray,
    slopes: np.ndarray,
    mode_state: np.ndarray,
    detector: np.ndarray,
    substeps: int,
    step_s: float,
    has_hysteresis: bool,
    stored_diag: np.ndarray,
    out_states: np.ndarray,
    out_hyst: np.ndarray,
    out_energy: np.ndarray,
    out_dissipated: np.ndarray,
    out_stored: np.ndarray,
    out_mode: np.ndarray,
    out_counts: np.ndarray,
) -> None:
    """Advance ``known.shape[0] - 1`` sample intervals of a circuit model (see above).

    As `run_steps`, plus: ``mode_state`` the circuit's mode, the fine segments left after a
    closing (see REFINE_LEVEL) and the mask of the operators moving with ``v_h`` where it is a
    state (see the tables below), ``detector`` the switching instants' peak detector (``[F_prev,
    last nonzero dF, last extremum, its sign (0 none), samples seen]``). At each sample instant
    the detector may start a ring (MODEL.md section 8). ``out_mode`` is the mode at the end of
    each interval, ``out_counts[:, 0]`` the sensor wakes and ``out_counts[:, 1]`` the events
    located in it.

    The tables (``phi_t``, ``charge``, ``forms``, ``active``) are those of mode ``m``'s table
    ``table_of[m, mask]``. Where ``element_dir[m]`` is not 0 the current through the element has
    that sign all through mode ``m`` (a conducting bridge, a ring): its voltage ``v_h`` then only
    moves one way, the operators in ``mask`` with it, and the element is the capacitance
    ``sum_{j in mask} w_j`` in series; the table has ``v_h`` as a state, and the next operator's
    engagement (its kink) is an event. Elsewhere ``v_h`` is solved block by block.
    """
    nz = phi_t.shape[2]
    n_kinks = 2 * play_state.size
    _circuit_steps(
        phi_t, charge, forms, active, guards, actions, scan_level, table_of, element_dir, constants, force_row,
        voltage_row, clamp_row, known, state, hyst_state, play_state, thresholds, slopes, mode_state, detector,
        substeps, step_s, has_hysteresis, stored_diag, out_states, out_hyst, out_energy, out_dissipated, out_stored,
        out_mode, out_counts, np.zeros((8, nz)), np.zeros(forms.shape[2] + 4), np.zeros((nz + 2, nz)),
        np.zeros(3, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(HYST_SLOTS), np.empty((2, nz)),
        np.empty(n_kinks), np.empty(n_kinks),
        np.zeros(actions.shape[0], dtype=np.bool_), np.zeros(phi_t.shape[0], dtype=np.bool_),
    )  # fmt: skip


@_without_refcounts  # see `_steps`
def _circuit_steps(
    phi_t: np.ndarray,
    charge: np.ndarray,
    forms: np.ndarray,
    active: np.ndarray,
    guards: np.ndarray,
    actions: np.ndarray,
    scan_level: np.ndarray,
    table_of: np.ndarray,
    element_dir: np.ndarray,
    constants: np.ndarray,
    force_row: np.ndarray,
    voltage_row: np.ndarray,
    clamp_row: np.ndarray,
    known: np.ndarray,
    state: np.ndarray,
    hyst_state: np.ndarray,
    play_state: np.ndarray,
    thresholds: np.ndarray,
    slopes: np.ndarray,
    mode_state: np.ndarray,
    detector: np.ndarray,
    substeps: int,
    step_s: float,
    has_hysteresis: bool,
    stored_diag: np.ndarray,
    out_states: np.ndarray,
    out_hyst: np.ndarray,
    out_energy: np.ndarray,
    out_dissipated: np.ndarray,
    out_stored: np.ndarray,
    out_mode: np.ndarray,
    out_counts: np.ndarray,
    vectors: np.ndarray,
    acc: np.ndarray,
    gram: np.ndarray,
    gram_key: np.ndarray,
    piece: np.ndarray,
    hyst: np.ndarray,
    rows: np.ndarray,
    kinks: np.ndarray,
    g_scratch: np.ndarray,
    guarded: np.ndarray,
    carries: np.ndarray,
) -> None:
    """`run_circuit_steps`' loop, with its scratch arrays: ``vectors`` the eight state vectors of
    a segment's walk (``z0 z z_seg e zb eb ztmp`` and the start of its open piece), ``piece``
    that piece (`_add_to_piece`), ``guarded[m]`` whether mode ``m`` has a guard
    to watch (the off mode of SECE and of the series SSHI has none but the sensor node's wake and
    brown-out), ``carries[t]`` whether current can flow through the terminals in table ``t`` (its
    charge rows are not all zero), the rest as named there."""
    ns = state.size
    nk = known.shape[1]
    nz = phi_t.shape[2]
    nf = forms.shape[2]
    i_vh = ns + nk
    i_dvh = nz - 1
    i_l = ns - 2
    i_vs = ns - 1
    sub_s = step_s / substeps
    kind = int(constants[CC_KIND])
    min_swing = constants[CC_MIN_SWING]
    levels = phi_t.shape[1] - 1
    total_ticks = np.int64(1) << levels
    z0, z, z_seg, e, zb, eb, ztmp = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4], vectors[5], vectors[6]
    piece_z = vectors[7]
    hyst[7] = 1.0 if kind in (KIND_BRIDGE, KIND_SSHI_PARALLEL) else 0.0
    hyst[8] = i_vh
    for c in range(nz):
        rows[0, c] = voltage_row[c]
        rows[1, c] = clamp_row[c]
    tick_s = sub_s / total_ticks
    n_guards = actions.shape[1]
    for t in range(charge.shape[0]):
        carries[t] = False
        for lv in range(charge.shape[1]):
            for c in range(nz):
                if charge[t, lv, c] != 0.0:
                    carries[t] = True
    for m in range(actions.shape[0]):
        guarded[m] = False
        for g in range(actions.shape[1]):
            if actions[m, g] != ACTION_NONE:
                guarded[m] = True
    vh = hyst_state[0]
    qp = hyst_state[1]
    mode = int(mode_state[0])
    refine = int(mode_state[1])
    mask = int(mode_state[2])
    for i in range(known.shape[0] - 1):
        for m in range(nf):
            out_energy[i, m] = 0.0
        dissipated = 0.0
        wakes = 0.0
        events = 0.0
        for sub in range(substeps):
            frac = sub / substeps
            for s in range(ns):
                z0[s] = state[s]
            for k in range(nk):
                rate = (known[i + 1, k] - known[i, k]) / step_s
                z0[ns + k] = known[i, k] + rate * frac * step_s
                z0[ns + nk + 1 + k] = rate
            z0[i_vh] = vh
            z0[i_dvh] = 0.0
            if sub == 0:
                # the switching instants: a causal peak detector on the sampled force
                force = _dot(force_row, z0)
                seen = detector[4]
                if seen > 0.0:
                    d = force - detector[0]
                    if d != 0.0:
                        if detector[1] != 0.0 and d * detector[1] < 0.0:
                            sign = 1.0 if detector[1] > 0.0 else -1.0  # a maximum at the previous sample
                            if detector[3] != sign and abs(detector[0] - detector[2]) >= min_swing:
                                detector[2] = detector[0]
                                detector[3] = sign
                                if kind != KIND_BRIDGE and mode <= 2:  # a ring in progress runs to its end
                                    v = _dot(voltage_row, z0)
                                    start = v != 0.0
                                    if kind == KIND_SSHI_SERIES:  # the bridge in series must conduct
                                        start = abs(v) > _dot(clamp_row, z0)
                                    if start:
                                        ring = 3 if v > 0.0 else 4
                                        going = element_dir[ring]
                                        if going != 0:
                                            # v_h a state in the ring: with no operator at its edge, the
                                            # element blocks until v_h has crossed its dead band to the
                                            # nearest edge (at once: no charge moves); where the drive
                                            # (v_p beyond 0, or beyond the clamp in series) is gone before
                                            # that, v_h stops there and no current flows: no ring
                                            edge = _next_kink(play_state, thresholds, slopes, 0, going)
                                            mask = _engaged(play_state, thresholds, slopes, vh, going)
                                            floor = _dot(clamp_row, z0) if kind == KIND_SSHI_SERIES else 0.0
                                            drive = going * v - floor
                                            if mask == 0 and going * (edge - vh) >= drive:
                                                vh += going * drive
                                                start = False
                                            elif mask == 0:
                                                vh = edge
                                                mask = _engaged(play_state, thresholds, slopes, vh, going)
                                            z0[i_vh] = vh
                                        if start:
                                            mode = ring
                        detector[1] = d
                else:
                    detector[2] = force
                detector[0] = force
                detector[4] = seen + 1.0
            # the sub-step in segments, each one mode with one v_h slope: a segment ends at
            # the next block boundary of its mode's scan length, or at an event
            _copy(z0, z)
            tick = np.int64(0)
            n_events = 0
            dv = 0.0
            while tick < total_ticks:
                # the mode's table: v_h a state moving d (see `run_circuit_steps`), or solved (d = 0)
                d = element_dir[mode] if mask != 0 else 0
                tab = table_of[mode, mask]
                scan = scan_level[mode, 0 if d != 0 else 1]  # the mode's scan for how v_h is found
                j = levels - max(scan, refine // REFINE_SEGMENTS)  # refine: segments left
                refine = max(refine - 1, 0)
                seg_end = min(((tick >> j) + 1) << j, total_ticks)
                # past MAX_EVENTS_PER_SUBSTEP: a ring's end (guard 0 of a ring mode), and beside a
                # parallel ring the bridge's blocking a millivolt inside its clamp
                n_check = n_guards
                skip = -1
                if n_events >= MAX_EVENTS_PER_SUBSTEP:
                    n_check = 1 if mode >= 3 else 0
                    if mode >= 5:
                        n_check = PAST_COUNT_BLOCK_GUARD + 1
                        skip = PAST_COUNT_BLOCK_GUARD - 1
                own = i_vh if d != 0 else -1  # v_h's row multiplied out
                hyst[9] = d
                hyst[12] = vh
                if d != 0:
                    hyst[10] = _next_kink(play_state, thresholds, slopes, mask, d)
                check = (guarded[mode] and n_check > 0) or d != 0
                aligned = (tick & ((np.int64(1) << j) - 1)) == 0 and seg_end - tick == np.int64(1) << j
                z[i_vh] = vh
                whole = False  # the tabled block taken whole, nothing crossed in it
                seg_level = 0
                q_base = 0.0
                # The element carries no current in this mode (the leads of SECE and of the series
                # SSHI open) and nothing else sets its voltage (the bridge's blocking, see
                # `_preferred_vh`): v_h holds, and the segment needs no solve and no trial walk.
                # Where v_h is a state, no solve and no trial walk either.
                held = has_hysteresis and not carries[tab] and hyst[7] == 0.0
                blocked = has_hysteresis and not carries[tab] and hyst[7] != 0.0  # (see `_solve_vh`)
                hyst[11] = 1.0 if blocked else 0.0
                unsolved = held or d != 0
                if unsolved:
                    dv = 0.0
                    vh_next = vh
                if has_hysteresis and aligned:  # one block: its charge row is in the table
                    seg_level = levels - j
                    seg_s = sub_s / (1 << seg_level)
                    z[i_dvh] = 0.0
                    q_base = _dot3(charge, tab, seg_level, z)
                    # the block's end is affine in the slope of v_h: zb(dv) = zb(0) + dv phi_t[dv_h]
                    _propagate(phi_t, tab, seg_level, z, zb, ns, seg_s, own)
                    if not unsolved:
                        slope = charge[tab, seg_level, i_dvh] / seg_s
                        pref = _preferred_vh(hyst, rows, mode, zb, vh)  # (mode 0: v_t does not depend on v_h)
                        vh_next = _solve_vh(
                            play_state, thresholds, slopes, slope, qp + q_base - slope * vh, pref, kinks, g_scratch,
                            blocked,
                        )  # fmt: skip
                        dv = (vh_next - vh) / seg_s
                        for a in range(nz):
                            zb[a] += dv * phi_t[tab, seg_level, i_dvh, a]
                    z[i_dvh] = dv
                    whole = not check or not _event_at(guards, actions, mode, zb, n_check, skip, hyst)
                if whole:
                    _fill(acc, 0.0)
                    # the block's charge: q_base had dv_h's term (the last) at 0, so this is the same sum
                    acc[nf] += q_base + charge[tab, seg_level, i_dvh] * dv
                    pc = _piece_of_level(levels, seg_level)
                    _gather_energies(forms, active, tab, pc, z, gram, gram_key, out_energy, i)
                    _copy(zb, z)
                    reached = seg_end
                else:
                    _copy(z, z_seg)  # the segment's start, for the walk again (z[i_dvh] is set there)
                    z[i_dvh] = dv if has_hysteresis else 0.0
                    _fill(e, 0.0)
                    e[i_dvh] = 1.0
                    _fill(acc, 0.0)
                    hyst[0] = 1.0 if has_hysteresis and not unsolved else 0.0
                    hyst[1] = vh
                    hyst[2] = qp
                    hyst[3] = dv
                    # Walk the segment in binary blocks until a guard is crossed (bisecting the
                    # block that crosses one down to a tick). With hysteresis the first walk is a
                    # trial, with ``e`` (z's sensitivity to dv_h) and the charge tracked: v_h is
                    # then solved at its end with the walk's charge, affine in the slope of v_h,
                    # and the same interval walked again with that slope, as the step's solution.
                    walk_end = seg_end
                    for walk in range(2):
                        trial = has_hysteresis and walk == 0 and not unsolved
                        walk_check = check and walk == 0
                        wt = tick
                        while wt < walk_end:
                            # the largest aligned binary block that fits, no longer than the mode's scan block
                            jb = levels - scan
                            while jb > 0 and (
                                (wt & ((np.int64(1) << jb) - 1)) != 0 or wt + (np.int64(1) << jb) > walk_end
                            ):
                                jb -= 1
                            lv = levels - jb
                            at_event = False
                            for fine in range(lv, levels + 2):
                                step = min(fine, levels)
                                block_s = tick_s * (np.int64(1) << (levels - step))
                                _propagate(phi_t, tab, step, z, zb, ns, block_s, own)
                                if trial:
                                    _propagate(phi_t, tab, step, e, eb, ns, block_s, own)
                                if walk_check and fine <= levels:
                                    hyst[4] = (wt + (np.int64(1) << (levels - step)) - tick) * tick_s
                                    hyst[5] = acc[nf] + _dot3(charge, tab, step, z)
                                    hyst[6] = acc[nf + 1] + _dot3(charge, tab, step, e)
                                    if _crossed(
                                        guards, actions, mode, zb, eb, hyst, rows, play_state, thresholds, slopes,
                                        kinks, g_scratch, ztmp, n_check, skip,
                                    ):  # fmt: skip
                                        continue  # the crossing is in this block: try its first half
                                _accumulate(charge, tab, step, z, e, trial, acc)
                                if not trial:  # the energies a digit of the walked ticks at a time
                                    _add_to_piece(
                                        forms, active, tab, levels - step, z, piece, piece_z, gram, gram_key,
                                        out_energy, i,
                                    )  # fmt: skip
                                _copy(zb, z)
                                if trial:
                                    _copy(eb, e)
                                wt += np.int64(1) << (levels - step)
                                if fine == lv:
                                    break  # the whole block, nothing crossed
                                # bisecting: the first half held no crossing, the second half does
                                at_event = fine == levels + 1  # took the finest step that crosses: the event
                            if at_event:
                                break
                        reached = wt
                        if not trial:
                            _end_piece(forms, active, tab, piece, piece_z, gram, gram_key, out_energy, i)
                            break
                        walked_s = (reached - tick) * tick_s
                        slope = acc[nf + 1] / walked_s
                        offset = qp + acc[nf] - dv * acc[nf + 1] - slope * vh
                        pref = _preferred_vh(hyst, rows, mode, z, vh)  # z: the walk's end
                        vh_next = _solve_vh(
                            play_state, thresholds, slopes, slope, offset, pref, kinks, g_scratch, blocked
                        )
                        dv = (vh_next - vh) / walked_s
                        vh_next = vh + dv * walked_s
                        _copy(z_seg, z)
                        z[i_dvh] = dv
                        _fill(acc, 0.0)
                        walk_end = reached
                if d != 0:
                    vh_next = z[i_vh]  # v_h a state: where the segment took it
                    if not whole and _kinked(hyst, z):
                        # The next operator engaged inside the last tick, and v_h went past its edge
                        # in the smaller capacitance: the charge that took it there is shared with the
                        # operators it engaged, as their capacitance would have taken it. That keeps
                        # the element's charge the charge that flowed (first order in the tick);
                        # what the shared voltage changes is second order.
                        kink = hyst[10]
                        before, after = 0.0, 0.0
                        for j2 in range(play_state.size):
                            if (mask >> j2) & 1:
                                before += slopes[j2]
                            elif slopes[j2] > 0.0 and d * (vh_next - play_state[j2]) >= thresholds[j2]:
                                after += slopes[j2]
                        vh_next = kink + (vh_next - kink) * before / (before + after)
                        z[i_vh] = vh_next
                if has_hysteresis:
                    total = 0.0
                    for j2 in range(play_state.size):
                        q = play(vh_next, play_state[j2], thresholds[j2])
                        dissipated += thresholds[j2] * slopes[j2] * abs(q - play_state[j2])
                        play_state[j2] = q
                        total += slopes[j2] * q
                    qp = total
                    vh = vh_next
                else:
                    qp += acc[nf]
                if not whole and (
                    reached < seg_end or (check and _event_at(guards, actions, mode, z, n_check, skip, hyst))
                ):
                    g = _first_crossed(guards, actions, mode, z, n_check, skip)
                    if g >= 0:
                        action = actions[mode, g]
                        nxt = _apply_action(action, z, e, acc, constants, i_l, i_vs, nf)
                        if action in RING_ENDS:
                            n_events = -1  # a ring's end: what chattered in it is over, count anew
                        if nxt >= 0:
                            mode = nxt
                        if nxt >= 0 or mask != 0:
                            # v_h a state from here if an operator moves with it (else solved until one
                            # does); in the same mode, an operator engaged in the same tick joins
                            mask = _engaged(play_state, thresholds, slopes, vh, element_dir[mode])
                        if has_hysteresis and mask == 0 and (mode in (1, 2) or mode >= 5 or action == ACTION_BURST):
                            # the bridge has just closed onto the storage (alone, or beside a
                            # parallel ring: modes 5-8), or the storage has just dropped under it:
                            # a fast transient; solve v_h in fine segments first
                            refine = (REFINE_LEVEL + 1) * REFINE_SEGMENTS - 1
                    elif _kinked(hyst, z):  # v_h has engaged the next operator
                        mask = _engaged(play_state, thresholds, slopes, vh, d)
                    elif _reversed(hyst, z):  # the current turned: the element blocks, v_h is solved
                        mask = 0
                    n_events += 1
                    acc[nf + 3] += 1.0
                elif mask == 0 and element_dir[mode] != 0:  # v_h solved here: does an operator move with it now?
                    mask = _engaged(play_state, thresholds, slopes, vh, element_dir[mode])
                for m in range(nf):
                    out_energy[i, m] += acc[m]
                wakes += acc[nf + 2]
                events += acc[nf + 3]
                tick = reached
            for s in range(ns):
                state[s] = z[s]
        _flush_energies(forms, active, gram, gram_key, out_energy, i)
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
        out_mode[i] = mode
        out_counts[i, 0] = wakes
        out_counts[i, 1] = events
    hyst_state[0] = vh
    hyst_state[1] = qp
    mode_state[0] = mode
    mode_state[1] = refine
    mode_state[2] = mask


@njit(cache=True)
def filter_df2t(b: np.ndarray, a: np.ndarray, x: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A direct-form II transposed filter (``a[0] == 1``): scipy.signal.lfilter's operations,
    in its order, so the same bits; ``state`` is not changed, the new one is returned."""
    z = state.copy()
    last = z.size - 1
    y = np.empty(x.size)
    b0 = b[0]
    for k in range(x.size):
        xn = x[k]
        yn = z[0] + b0 * xn
        for n in range(last):
            z[n] = z[n + 1] + xn * b[n + 1] - yn * a[n + 1]
        z[last] = xn * b[last + 1] - yn * a[last + 1]
        y[k] = yn
    return y, z
