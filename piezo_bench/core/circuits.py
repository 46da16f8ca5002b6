"""Harvesting interface circuits on the stack's terminals (MODEL.md section 8).

The circuit sits on ``(v_p, i_p)``, after the hysteresis element, and ends in a storage
capacitor ``C_s`` at ``V_s`` drained by a DC load. Every circuit is piecewise linear: in
each *mode* (diodes off, bridge conducting one way or the other, the inductor ring of an
SSHI inversion or a SECE extraction) the plant and the circuit are one linear system with
two more states, the inductor current ``i_L`` and ``V_s`` (three with the sensor node: its
supply, 1 while it runs, before them). `CircuitSimulator` steps it as
exactly as `StepSimulator` steps the resistor: first-order hold, exact transition and
energy integrals, and the mode changes located inside the step (a diode's current back at
zero, ``abs(v_p)`` reaching ``V_s + 2 V_D``, the ring's end, the sensor's wake) to
``H / 2^16`` or finer (MIN_EVENT_LEVELS), the step then restarting from that instant in the
next mode.

The hysteresis element's voltage ``v_h`` is solved block by block where nothing fixes the
sign of its current (the leads open, the bridge blocking); where the mode does (a conducting
bridge, a ring) ``v_h`` moves one way and the element is exactly a capacitor, the sum of the
weights of the play operators at their edges: ``v_h`` is then one more state, and an operator
engaging one more event (RING_BLOCKS_ELEMENT).

Diodes are a forward drop ``V_D`` and an on-resistance ``R_on`` each (SPICE's simplest
diode; the bridge conducts through two); the ideal diode of the closed forms is
``R_on -> 0``: 1 Ohm against the stack's ``1 / (omega C_F)`` of 22 kOhm at 2 Hz. In the
series SSHI the ring runs through the two diodes, and ``gamma`` is the whole loop's.
Switching instants come from a causal peak detector on the sampled force (one sample
after each extremum, with ``min_swing_n``); a ring in progress runs to its end. The
ring's series resistance gives the inversion factor,
``R_inv = -(2 / pi) ln(gamma) sqrt(L_inv / C_F)``; ``gamma = 0`` is a lossless discharge
to ``v_p = 0`` whose inductor energy the switch dissipates.

Energy, exactly per step: ``E_ele = E_dc_load + E_diodes + E_switch + dE_storage +
dE_inductor`` (``E_dc_load`` is the energy charged into a battery, burnt in ``R_dc``, or
drawn by the sensor node: quiescent plus ``E_burst`` per wake).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
    KIND_SECE,
    KIND_SSHI_PARALLEL,
    KIND_SSHI_SERIES,
    PIECE_BITS,
    PIECE_MULTIPLES,
)
from .errors import ParameterError, require_positive
from .kernels import run_circuit_steps
from .linear import FohSystem, discretise_foh, expm_of_multiples
from .params import CIRCUITS, DC_LOADS, CircuitParams, TransducerParams
from .stepping import CoupledModel, StepFrame, checked_known, concatenate_frames

__all__ = [
    'CIRCUITS',
    'CIRCUIT_FLOWS',
    'DC_LOADS',
    'CircuitFrame',
    'CircuitModel',
    'CircuitParams',
    'CircuitSimulator',
    'build_circuit_model',
    'inversion_resistance_ohm',
]

FloatArray = NDArray[np.float64]

#: Flows integrated exactly over each step of a circuit model, in this order (the first
#: three are `ENERGY_FLOWS`).
CIRCUIT_FLOWS: tuple[str, ...] = ('mechanical_net', 'electrical', 'damping', 'dc_load', 'diodes', 'switch')
#: An event is located inside a sub-step ``H`` by bisection to ``H / 2^levels``: to at least
#: ``H / 2^MIN_EVENT_LEVELS`` (15 ns at 1 kHz, against the 7 us of the bridge's closing
#: transient, the fastest thing in these circuits) and to ``2^-EVENT_LEVELS_BELOW_RING`` of a
#: ring's scan block (1e-5 of its period at RING_BLOCKS_PARALLEL). Each level below costs every
#: event a propagation more, and as much again walking back onto the block grid. Measured
#: against ``H / 2^24``, 60 s class C road: SECE 26 % faster and the bridge 20 %; powers
#: within 8e-5 on roads C and E and the UTM, energy balances as they were. (On road A at
#: 5 km/h the parallel SSHI's power moves 1.2 %, as much as between depths 20, 22, 24 and 26:
#: the peak detector, on a force nudged by rounding, fires rings a sample apart.)
MIN_EVENT_LEVELS = 16
EVENT_LEVELS_BELOW_RING = 8
#: The finest scan a ring may need (``H / 2^20``); a shorter ring is refused.
MAX_RING_LEVEL = 20
#: How far past its threshold a diode's voltage must go to start or stop conducting [V].
DIODE_TOLERANCE_V = 1e-9
#: How far inside its clamp ``v_p`` must go for the bridge beside a parallel ring to block once
#: a sub-step has had its count of events (the kernels' MAX_EVENTS_PER_SUBSTEP) [V].
HELD_BRIDGE_TOLERANCE_V = 1e-3
#: The sensor node's brown-out guard is moved this far out of reach while the node is off [V]
#: (any positive value does: nothing drains V_s below 0 then; a small one keeps ``offset - V_s``
#: to 1e-13 V).
BROWNOUT_GUARD_OFFSET_V = 1e3
#: Where the hysteresis voltage is solved (where no mode fixes the sign of the element's
#: current: the parallel SSHI's ring with the bridge conducting beside it, modes 5-8; a mode
#: entered with no operator at its edge, until one is; everywhere with ELEMENT_MODES emptied,
#: as a test does to compare), it is solved once per block, linear in between, and blocks are
#: shorter where charge moves fast: a ring in RING_BLOCKS blocks per period, a conducting
#: bridge in H / 2^COND_LEVEL. Measured when every mode solved it (session 15), 60 s class C
#: road and 10 s UTM sine 1 kN 2 Hz: the stack's energy balance of SSHI parallel on the road
#: went from 5.2e-4 at 64 ring blocks to 3.4e-5 at 256, SECE's on the UTM from 1.1e-2 at 8 to
#: 1.1e-5, the bridge's on the road from 1.6e-3 at COND_LEVEL 0 to 1.1e-5 at 3; the parallel
#: SSHI's on road A at 5 / 20 km/h from 2.2e-4 / 9.7e-5 at 256 to 5.7e-5 / 2.5e-5 at
#: RING_BLOCKS_PARALLEL. Without hysteresis (no v_h to solve) the rings need only
#: RING_BLOCKS_LINEAR, to see their end.
RING_BLOCKS = 256.0
RING_BLOCKS_PARALLEL = 512.0
COND_LEVEL = 5
RING_BLOCKS_LINEAR = 8.0
#: Where the current through the hysteresis element keeps one sign all through a mode (a
#: conducting bridge, a ring: ELEMENT_DIRECTIONS), ``v_h`` moves one way, and the operators at
#: their edges with it: the element is then exactly the capacitance ``sum_j w_j`` of those
#: operators, and ``v_h`` one more state of the mode's linear system, with no v_h to solve and
#: no blocks to solve it in. An operator engaging is an event (a kink of the element), its
#: table that of the new set of operators. A ring is then scanned in RING_BLOCKS_ELEMENT
#: blocks a period (of ``L_inv`` with ``C_F``; the element's capacitance in series shortens
#: it, to half with ``w_1`` alone), only to see its end. The operators engage in the order of
#: their thresholds (see `_kernels._engaged`): a table for each of those sets, ``n`` of them.
RING_BLOCKS_ELEMENT = 16.0
ELEMENT_DIRECTIONS = {1: 1, 2: -1, 3: 1, 4: -1}

_KINDS = {
    'bridge': KIND_BRIDGE,
    'sshi_parallel': KIND_SSHI_PARALLEL,
    'sshi_series': KIND_SSHI_SERIES,
    'sece': KIND_SECE,
}
#: Modes: 0 off (leads open or bridge blocking), 1 / 2 bridge conducting with v_p > 0 / < 0,
#: 3 / 4 the inductor ring started with v_p > 0 / < 0; the parallel SSHI's ring with the bridge
#: conducting beside it (the road pushed ``abs(v_p)`` past the clamp during the ring): 5 / 6
#: ring 3 with the bridge conducting with v_p > 0 / < 0, 7 / 8 ring 4 likewise.
MODE_NAMES: tuple[str, ...] = (
    'off',
    'conducting+',
    'conducting-',
    'ring+',
    'ring-',
    'ring+ conducting+',
    'ring+ conducting-',
    'ring- conducting+',
    'ring- conducting-',
)
#: The parallel SSHI's ring modes with the bridge conducting: (ring mode, bridge mode) of each.
RING_CONDUCTING: dict[int, tuple[int, int]] = {5: (3, 1), 6: (3, 2), 7: (4, 1), 8: (4, 2)}
#: The modes of ELEMENT_DIRECTIONS each circuit enters.
ELEMENT_MODES = {'bridge': (1, 2), 'sshi_parallel': (1, 2, 3, 4), 'sshi_series': (3, 4), 'sece': (3, 4)}


@dataclass(frozen=True)
class ElementStateSystem(FohSystem):
    """A mode's `FohSystem` with the hysteresis element's voltage, an input there, made a state:
    ``v_h' = i_p / C_h`` (``element_row`` the current's row over ``z`` over ``C_h``, the element's
    capacitance), in place of its first-order hold, at ``element_index`` of the augmented state."""

    element_row: FloatArray = field(default_factory=lambda: np.zeros(0))
    element_index: int = 0

    def augmented(self) -> FloatArray:
        a_aug = super().augmented()
        a_aug[self.element_index] = self.element_row
        return a_aug


def inversion_resistance_ohm(gamma: float, inductance_h: float, capacitance_f: float) -> float:
    """``R_inv = -(2 / pi) ln(gamma) sqrt(L_inv / C_F)``: the ring that inverts ``v_p`` to ``-gamma v_p``."""
    return -(2.0 / math.pi) * math.log(gamma) * math.sqrt(inductance_h / capacitance_f)


@dataclass(frozen=True)
class CircuitModel:
    """A plant closed by a circuit: one `FohSystem` per mode over the same state.

    States: the plant's, then (the sensor node only) its supply, then ``i_L`` and ``V_s``;
    inputs: the plant's known inputs, a constant 1 (diode drops, thresholds) and ``v_h``. ``outputs`` is a
    `CoupledModel` for the mode-independent outputs (its ``current`` row is not used:
    ``current_rows[mode]`` is).
    """

    params: CircuitParams
    outputs: CoupledModel
    systems: tuple[FohSystem, ...]
    flow_weights: tuple[tuple[FloatArray, ...], ...]
    charge_rows: tuple[FloatArray, ...]
    current_rows: FloatArray
    rectified_rows: FloatArray
    guards: FloatArray
    actions: NDArray[np.int64]
    ring_period_s: float
    constants: FloatArray
    force_row: FloatArray
    voltage_row: FloatArray
    clamp_row: FloatArray
    initial_storage_v: float


def build_circuit_model(plant: CoupledModel, params: CircuitParams) -> CircuitModel:
    """Close ``plant`` (built with its leads open, ``G = 0``) with the circuit ``params``."""
    if params.is_resistive:
        msg = 'the resistive load is a conductance of the plant itself (build the plant with G = 1/R)'
        raise ParameterError(msg)
    stack: TransducerParams = plant.transducer
    sys0 = plant.system
    ns, nk = sys0.n_states, len(plant.known_names)
    sensor = params.dc_load == 'sensor'
    nsh, nuh = ns + (3 if sensor else 2), nk + 2  # the sensor node's supply state before i_L
    nz = nsh + 2 * nuh
    i_l, i_vs, i_one, i_vh = nsh - 2, nsh - 1, nsh + nk, nsh + nk + 1
    i_supply = ns  # (sensor node only)
    i_vt = plant.state_index('internal_voltage')

    def unit(i: int) -> FloatArray:
        e = np.zeros(nz)
        e[i] = 1.0
        return e

    old_to_new = np.array(
        [*range(ns), *(nsh + k for k in range(nk)), i_vh, *(nsh + nuh + k for k in range(nk)), nz - 1]
    )

    def remap(row: FloatArray) -> FloatArray:
        new = np.zeros(nz)
        new[old_to_new] = row
        return new

    def remap_matrix(m: FloatArray) -> FloatArray:
        new = np.zeros((nz, nz))
        new[np.ix_(old_to_new, old_to_new)] = m
        return new

    def sym(a: FloatArray, b: FloatArray) -> FloatArray:
        return 0.5 * (np.outer(a, b) + np.outer(b, a))

    base = np.zeros((nsh, nz))  # d/dt of the states, as rows over z
    base[:ns, :ns] = sys0.a
    base[:ns, old_to_new[ns : ns + nk + 1]] = sys0.b
    base[:ns, old_to_new[ns + nk + 1 :]] = sys0.b_rate
    v = unit(i_vt) - unit(i_vh)  # v_p = v_t - v_h
    clamp = unit(i_vs) + 2.0 * params.diode_drop_v * unit(i_one)  # V_s + 2 V_D
    r_on = params.diode_resistance_ohm
    c_f = stack.capacitance_f + stack.coupling_n_per_v**2 / stack.stiffness_n_per_m
    ind = params.inversion_inductance_h
    lossless_ring = params.circuit == 'sece' or (params.circuit == 'sshi_parallel' and params.gamma == 0.0)
    r_inv = 0.0 if lossless_ring else inversion_resistance_ohm(params.gamma, ind, c_f)
    if params.circuit == 'sshi_series' and not lossless_ring:
        # the series ring runs through two conducting diodes: gamma is the whole loop's
        r_inv -= 2.0 * r_on
        if r_inv < 0.0:
            msg = (
                f'gamma = {params.gamma!r} needs a ring resistance of {r_inv + 2.0 * r_on:.3g} Ohm, less than '
                f'the two diodes in it ({2.0 * r_on:.3g} Ohm): lower gamma or diode_resistance_ohm'
            )
            raise ParameterError(msg)
    zero = np.zeros(nz)
    kind = _KINDS[params.circuit]
    # per mode: port current i_p, rectified current into storage, ring equation L i_L'
    modes: list[tuple[FloatArray, FloatArray, FloatArray]] = [(zero, zero, zero)]
    conduct_pos = (v - clamp) / (2.0 * r_on)  # through two diodes of the bridge
    conduct_neg = (v + clamp) / (2.0 * r_on)
    if kind in (KIND_BRIDGE, KIND_SSHI_PARALLEL):
        modes += [(conduct_pos, conduct_pos, zero), (conduct_neg, -conduct_neg, zero)]
    else:
        modes += [(zero, zero, zero), (zero, zero, zero)]  # never entered
    i_ring = unit(i_l)
    if kind == KIND_SSHI_SERIES:  # through the bridge into storage
        r_loop = r_inv + 2.0 * r_on
        modes += [
            (i_ring, i_ring, v - clamp - r_loop * i_ring),
            (i_ring, -i_ring, v + clamp - r_loop * i_ring),
        ]
    else:  # across the stack (SSHI parallel, SECE; never entered by the bridge)
        modes += [(i_ring, zero, v - r_inv * i_ring), (i_ring, zero, v - r_inv * i_ring)]
    if kind == KIND_SSHI_PARALLEL:  # the ring with the bridge beside it conducting too
        bridge = {1: conduct_pos, 2: -conduct_neg}  # the current into storage
        for _, bridge_mode in RING_CONDUCTING.values():
            rect = bridge[bridge_mode]
            port = conduct_pos if bridge_mode == 1 else conduct_neg
            modes.append((i_ring + port, rect, v - r_inv * i_ring))
    if params.dc_load == 'resistor':
        drain = unit(i_vs) / params.dc_load_ohm
    elif sensor:  # while it runs (its supply state at 1)
        drain = params.sensor_quiescent_a * unit(i_supply)
    else:
        drain = zero
    mech = remap_matrix(plant.energy_weights[0])
    damping = remap_matrix(plant.energy_weights[2])
    systems, weights, charges, currents, rectified = [], [], [], [], []
    for m, (current, rect, ring) in enumerate(modes):
        d = base.copy()
        d[i_vt] -= current / stack.capacitance_f  # C v_t' = T x' - i_p
        d[i_l] = ring / ind
        if not params.holds_voltage:
            d[i_vs] = (rect - drain) / params.storage_f
        systems.append(FohSystem(a=d[:, :nsh], b=d[:, nsh : nsh + nuh], b_rate=d[:, nsh + nuh :]))
        if params.dc_load == 'battery':
            dc = sym(unit(i_vs), rect)  # charged into the battery
        elif params.dc_load == 'resistor':
            dc = np.outer(unit(i_vs), unit(i_vs)) / params.dc_load_ohm
        else:
            dc = params.sensor_quiescent_a * sym(unit(i_vs), unit(i_supply))
        conducting = m in (1, 2) or m in RING_CONDUCTING or (kind == KIND_SSHI_SERIES and m in (3, 4))
        diodes = (
            2.0 * params.diode_drop_v * sym(unit(i_one), rect) + 2.0 * r_on * np.outer(rect, rect)
            if conducting
            else 0 * dc
        )
        switch = r_inv * np.outer(i_ring, i_ring) if m >= 3 else 0 * dc
        weights.append((mech, sym(v, current), damping, dc, diodes, switch))
        charges.append(current)
        currents.append(current)
        rectified.append(rect)
    # guards (crossed where > 0) and what crossing them does
    n_guards = 5 if sensor else 4
    guards = np.zeros((len(modes), n_guards, nz))
    actions = np.full((len(modes), n_guards), ACTION_NONE, dtype=np.int64)

    def guard(m: int, g: int, row: FloatArray, action: int) -> None:
        guards[m, g] = row
        actions[m, g] = action

    if kind in (KIND_BRIDGE, KIND_SSHI_PARALLEL):
        # abs(v_p) reaches V_s + 2 V_D: the bridge starts to conduct; its current is back
        # at zero: it blocks. Both by a nanovolt, so that a bridge on the edge (v_p held at
        # V_s + 2 V_D by the hysteresis element's dead band) does not chatter on rounding
        tol = DIODE_TOLERANCE_V * unit(i_one)
        guard(0, 0, v - clamp - tol, 1)
        guard(0, 1, -v - clamp - tol, 2)
        guard(1, 0, -(v - clamp) - tol, 0)
        guard(2, 0, v + clamp - tol, 0)
    if kind == KIND_SECE or (kind == KIND_SSHI_PARALLEL and params.gamma == 0.0):
        end = ACTION_TRANSFER if kind == KIND_SECE else ACTION_DUMP
        guard(3, 0, -v, end)  # discharged to v_p = 0 (a quarter period)
        guard(4, 0, v, end)
    else:  # the ring's current is back at zero (half a period); the switch opens
        guard(3, 0, -i_ring, ACTION_DUMP)
        guard(4, 0, i_ring, ACTION_DUMP)
    if kind == KIND_SSHI_PARALLEL:
        # the bridge beside the ring conducts while abs(v_p) >= V_s + 2 V_D, as it does without it
        ends = {1: ACTION_DUMP_CONDUCTING_POS, 2: ACTION_DUMP_CONDUCTING_NEG}
        for both, (ring_mode, bridge_mode) in RING_CONDUCTING.items():
            starts = (v - clamp - tol) if bridge_mode == 1 else (-v - clamp - tol)
            guard(ring_mode, bridge_mode, starts, both)
            guard(both, 0, -i_ring if ring_mode == 3 else i_ring, ends[bridge_mode])  # the ring ends
            guard(both, 1, guards[bridge_mode, 0], ring_mode)  # the bridge blocks again
            wider = guards[bridge_mode, 0] - (HELD_BRIDGE_TOLERANCE_V - DIODE_TOLERANCE_V) * unit(i_one)
            guard(both, 2, wider, ring_mode)  # ... past the count of events (see the kernels)
    if sensor:
        wake = unit(i_vs) - params.sensor_on_v * unit(i_one)
        # C_s empty (V_s below 0) while the node runs; never crossed while it is browned out
        empty = -unit(i_vs) + BROWNOUT_GUARD_OFFSET_V * (unit(i_supply) - unit(i_one))
        for m in range(len(modes)):
            guard(m, 3, wake, ACTION_BURST)
            guard(m, 4, empty, ACTION_BROWNOUT)
    constants = np.zeros(8)
    constants[CC_SUPPLY] = i_supply if sensor else -1
    constants[CC_INDUCTANCE] = ind
    constants[CC_EFFICIENCY] = params.conversion_efficiency if kind == KIND_SECE else 0.0
    constants[CC_STORAGE_F] = params.storage_f
    constants[CC_BURST_J] = params.sensor_burst_j
    constants[CC_BATTERY] = 1.0 if params.holds_voltage else 0.0
    constants[CC_MIN_SWING] = params.min_swing_n
    constants[CC_KIND] = kind
    outputs = CoupledModel(
        system=systems[0],
        state_names=(
            *plant.state_names,
            *(('sensor_supply',) if sensor else ()),
            'inductor_current',
            'storage_voltage',
        ),
        known_names=(*plant.known_names, 'one'),
        output_rows={**{name: remap(row) for name, row in plant.output_rows.items()}, 'voltage': v},
        energy_weights=weights[0][:3],
        charge_row=charges[0],
        initial_state_map=np.vstack(
            [np.hstack([plant.initial_state_map, np.zeros((ns, 1))]), np.zeros((nsh - ns, nk + 1))]
        ),
        transducer=stack,
        conductance_s=0.0,
    )
    return CircuitModel(
        params=params,
        outputs=outputs,
        systems=tuple(systems),
        flow_weights=tuple(weights),
        charge_rows=tuple(charges),
        current_rows=np.array(currents),
        rectified_rows=np.array(rectified),
        guards=guards,
        actions=actions,
        ring_period_s=2.0 * math.pi * math.sqrt(ind * c_f),
        constants=constants,
        force_row=remap(plant.output_rows['force']),
        voltage_row=v,
        clamp_row=clamp,
        initial_storage_v=params.battery_v if params.holds_voltage else params.initial_storage_v,
    )


#: Tables of the models built lately, by their matrices: a study runs the same circuit again.
_TABLE_CACHE: dict[bytes, tuple[FloatArray, FloatArray, FloatArray]] = {}
_TABLE_CACHE_SIZE = 128  # (a parallel SSHI's model has 21: 9 modes, 4 x 3 operator sets)


#: The kernel's arrays of the models built lately, stacked from their tables (read, never
#: written): stacking copies every table, ~17 MB of forms for a parallel SSHI, at each run.
_STACKED_CACHE: dict[tuple[object, ...], tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]] = {}
_STACKED_CACHE_SIZE = 4


def _table_key(
    system: FohSystem, weights: tuple[FloatArray, ...], charge_row: FloatArray, step_s: float, levels: int
) -> bytes:
    return b''.join(
        [system.augmented().tobytes(), charge_row.tobytes()]
        + [w.tobytes() for w in weights]
        + [np.array([step_s, levels], dtype=np.float64).tobytes()]
    )


def _cached_level_tables(
    key: bytes,
    system: FohSystem,
    weights: tuple[FloatArray, ...],
    charge_row: FloatArray,
    step_s: float,
    levels: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    tables = _TABLE_CACHE.get(key)
    if tables is None:
        tables = _level_tables(system, weights, charge_row, step_s, levels)
        _remember(_TABLE_CACHE, key, tables, _TABLE_CACHE_SIZE)
    return tables


def _stacked_tables(
    systems: list[FohSystem],
    weights: list[tuple[FloatArray, ...]],
    charges: list[FloatArray],
    step_s: float,
    levels: int,
    supply: int,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The kernel's ``phi_t``, ``charge``, ``forms`` and ``active`` for the tables of ``systems``;
    ``supply`` the sensor node's supply state (-1 none), whose row is held exactly."""
    keys = [_table_key(*args, step_s, levels) for args in zip(systems, weights, charges, strict=True)]
    key = (*keys, supply)
    stacked = _STACKED_CACHE.get(key)
    if stacked is not None:
        return stacked
    tables = [
        _cached_level_tables(k, system, weight, charge, step_s, levels)
        for k, system, weight, charge in zip(keys, systems, weights, charges, strict=True)
    ]
    # the kernel reads the transitions by column (see `_kernels._propagate`)
    phi_t = np.ascontiguousarray(np.array([t[0] for t in tables]).transpose(0, 1, 3, 2))
    if supply >= 0:  # it does not move: its row exactly (expm's is not)
        phi_t[:, :, :, supply] = 0.0
        phi_t[:, :, supply, supply] = 1.0
    forms = np.ascontiguousarray(np.array([t[2] for t in tables]))
    active = np.any(forms != 0.0, axis=(1, 3, 4))  # by table and flow
    stacked = (phi_t, np.ascontiguousarray(np.array([t[1] for t in tables])), forms, active)
    _remember(_STACKED_CACHE, key, stacked, _STACKED_CACHE_SIZE)
    return stacked


def _remember(cache: dict[Any, Any], key: Any, value: Any, size: int) -> None:
    """``cache[key] = value``, the oldest entry dropped first if ``cache`` holds ``size``."""
    if len(cache) >= size:
        cache.pop(next(iter(cache)))
    cache[key] = value


def _level_tables(
    system: FohSystem, weights: tuple[FloatArray, ...], charge_row: FloatArray, step_s: float, levels: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Transition and terminal-charge row over ``step_s / 2^l``, l = 0..levels, and the energy
    forms by piece (``_circuit_codes.PIECE_BITS``): ``k`` blocks of ``2^(4 g)`` ticks.

    The finest level is discretised directly; coarser ones double it exactly
    (``Gamma(2h) = Gamma(h) + Phi(h) Gamma(h)``, ``W(2h) = W(h) + Phi(h)^T W(h) Phi(h)``),
    with each level's own ``Phi`` from its exponential (a squared near-identity would lose
    the digits a fine step's change lives in). A piece of ``k`` blocks is its binary digits'
    blocks in turn, the largest first: ``W(a + b) = W(a) + Phi(a)^T W(b) Phi(a)``.
    """
    a_aug = system.augmented()
    nz = a_aug.shape[0]
    finest = discretise_foh(system, step_s / 2**levels, list(weights))
    phi = np.empty((levels + 1, nz, nz))
    charge = np.empty((levels + 1, nz))
    level_forms = np.zeros((levels + 1, len(weights), nz, nz))
    phi[levels] = finest.transition
    integral = finest.integral
    charge[levels] = charge_row @ integral
    level_forms[levels] = finest.quadratic_forms
    exponentials = expm_of_multiples(a_aug, [step_s / 2**lv for lv in range(levels)])
    flowing = [f for f, w in enumerate(weights) if np.any(w)]  # (the others are zero at every level)
    for lv in range(levels - 1, -1, -1):
        p = phi[lv + 1]
        integral = integral + p @ integral
        charge[lv] = charge_row @ integral
        level_forms[lv, flowing] = level_forms[lv + 1, flowing] + _moved(p, level_forms[lv + 1, flowing])
        phi[lv] = exponentials[lv]
    digits = levels // PIECE_BITS + 1
    forms = np.zeros((digits * PIECE_MULTIPLES, len(weights), nz, nz))
    for g in range(digits):
        for k in range(1, PIECE_MULTIPLES + 1):
            if k << (PIECE_BITS * g) > 1 << levels:
                break  # longer than the sub-step
            top = k.bit_length() - 1  # the piece's first block: 2^(4 g + top) ticks
            lv = levels - PIECE_BITS * g - top
            here = g * PIECE_MULTIPLES + k - 1
            forms[here] = level_forms[lv]
            rest = k - (1 << top)
            if rest:
                forms[here, flowing] += _moved(phi[lv], forms[g * PIECE_MULTIPLES + rest - 1, flowing])
    return phi, charge, forms


def _moved(p: FloatArray, forms: FloatArray) -> FloatArray:
    """``Phi^T W_f Phi`` for each form ``W_f`` of ``forms``: the forms of what follows a block ``Phi``."""
    return np.asarray(p.T @ forms @ p)  # (matmul broadcasts over the flows; einsum's three operands are slow)


@dataclass
class CircuitFrame(StepFrame):
    """A `StepFrame` of a circuit model, with the circuit's own per-interval figures.

    ``energy`` has the columns of `CIRCUIT_FLOWS`; ``modes`` the mode at each sample;
    ``wakes`` the sensor wakes and ``events`` the located events in the interval that ends
    at each sample.
    """

    modes: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    wakes: FloatArray = field(default_factory=lambda: np.zeros(0))
    events: FloatArray = field(default_factory=lambda: np.zeros(0))
    circuit: CircuitModel | None = field(default=None, repr=False)

    def output(self, name: str) -> FloatArray:
        if name != 'current':
            return super().output(name)
        assert self.circuit is not None
        return self._per_mode(self.circuit.current_rows)

    def rectified_current(self) -> FloatArray:
        """Current from the circuit into storage at each sample [A]."""
        assert self.circuit is not None
        return self._per_mode(self.circuit.rectified_rows)

    def _per_mode(self, rows: FloatArray) -> FloatArray:
        ns, nk = self.states.shape[1], self.known.shape[1]
        r = rows[self.modes]
        value = np.einsum('ij,ij->i', self.states, r[:, :ns]) + np.einsum('ij,ij->i', self.known, r[:, ns : ns + nk])
        return np.asarray(value + self.hysteresis_voltage * r[:, ns + nk], dtype=np.float64)

    @classmethod
    def concatenate(cls, frames: list[CircuitFrame]) -> CircuitFrame:
        """Consecutive frames of one simulator as one frame."""
        base = concatenate_frames(list(frames))
        return cls(
            **{f: getattr(base, f) for f in base.__dataclass_fields__},
            modes=np.concatenate([f.modes for f in frames]),
            wakes=np.concatenate([f.wakes for f in frames]),
            events=np.concatenate([f.events for f in frames]),
            circuit=frames[0].circuit,
        )

    @property
    def storage_voltage(self) -> FloatArray:
        return np.asarray(self.states[:, -1])

    @property
    def inductor_current(self) -> FloatArray:
        return np.asarray(self.states[:, -2])


class CircuitSimulator:
    """Advance a `CircuitModel` at a fixed sample period, frame after frame (as `StepSimulator`).

    The known inputs are the plant's (the force for the UTM, the road height for the car).
    """

    def __init__(self, model: CircuitModel, sample_period_s: float, substeps: int = 1) -> None:
        if not isinstance(substeps, int) or substeps < 1:
            msg = f'substeps must be a positive integer, got {substeps!r}'
            raise ParameterError(msg)
        require_positive('sample_period_s', sample_period_s)
        self.model = model
        self.sample_period_s = float(sample_period_s)
        self.substeps = substeps
        sub_s = self.sample_period_s / substeps
        hyst = model.outputs.hysteresis
        hysteresis = hyst.n_operators > 0
        # v_h a state where the element's current keeps its sign (see RING_BLOCKS_ELEMENT)
        element_modes = ELEMENT_MODES[model.params.circuit] if hysteresis else ()
        # rings are scanned in blocks of at most an eighth of their period, so that a ring
        # that starts and ends inside one sub-step is still seen to end
        blocks = RING_BLOCKS_LINEAR
        if hysteresis:
            blocks = RING_BLOCKS_PARALLEL if model.params.circuit == 'sshi_parallel' else RING_BLOCKS
        rings = model.params.circuit != 'bridge'

        def ring_level_of(blocks: float) -> int:
            return max(0, math.ceil(math.log2(sub_s / (model.ring_period_s / blocks)))) if rings else 0

        # the finest scan is a ring's with v_h solved (which every ring may need at times; the
        # element's RING_BLOCKS_ELEMENT is coarser)
        ring_level = ring_level_of(blocks)
        element_ring_level = ring_level_of(RING_BLOCKS_ELEMENT) if element_modes else ring_level
        if ring_level > MAX_RING_LEVEL:
            msg = (
                f'inversion_inductance_h = {model.params.inversion_inductance_h!r} H rings in '
                f'{model.ring_period_s:.3g} s, too short to resolve in a step of {sub_s:g} s'
            )
            raise ParameterError(msg)
        levels = max(MIN_EVENT_LEVELS, ring_level + EVENT_LEVELS_BELOW_RING)
        systems, weights, charges = list(model.systems), list(model.flow_weights), list(model.charge_rows)
        n_modes = len(systems)
        n_masks = 1 << hyst.n_operators
        self._table_of = np.tile(np.arange(n_modes, dtype=np.int64)[:, None], (1, n_masks))
        # the sets of operators that move with v_h: those of weight > 0 up to a threshold
        operators = [(j, r) for j, (r, w) in enumerate(zip(hyst.thresholds_v, hyst.slopes_f, strict=True)) if w > 0.0]
        masks = {sum(1 << j for j, r in operators if r <= widest) for _, widest in operators}
        self._element_dir = np.zeros(n_modes, dtype=np.int64)
        i_vh = model.outputs.system.n_states + len(model.outputs.known_names)
        for m in element_modes:
            self._element_dir[m] = ELEMENT_DIRECTIONS[m]
            base = model.systems[m]
            if np.any(base.b_rate[:, -1]):  # v_h's slope drives nothing but v_h
                msg = f'circuit mode {m} depends on the rate of the hysteresis voltage'
                raise ParameterError(msg)
            for mask in sorted(masks):
                capacitance = sum(w for j, w in enumerate(hyst.slopes_f) if (mask >> j) & 1)
                self._table_of[m, mask] = len(systems)
                row = model.current_rows[m] / capacitance
                systems.append(
                    ElementStateSystem(a=base.a, b=base.b, b_rate=base.b_rate, element_row=row, element_index=i_vh)
                )
                weights.append(model.flow_weights[m])
                charges.append(model.charge_rows[m])
        self._supply = int(model.constants[CC_SUPPLY])  # the sensor node's supply state, -1 none
        self._phi_t, self._charge, self._forms, self._active = _stacked_tables(
            systems, weights, charges, sub_s, levels, self._supply
        )
        cond_level = COND_LEVEL if hysteresis else 0
        beside = [max(ring_level, cond_level)] * (len(model.systems) - 5)  # the parallel ring's modes 5-8
        solved = np.array([0, cond_level, cond_level, ring_level, ring_level, *beside], dtype=np.int64)
        # each mode's scan where v_h is a state (column 0) and where it is solved (column 1: the
        # element modes too, entered with no operator at its edge or after the current turned)
        self._scan = np.ascontiguousarray(np.column_stack([solved, solved]))
        for m in element_modes:
            self._scan[m, 0] = element_ring_level if m >= 3 else 0
        outputs = model.outputs
        self._thresholds = np.array(hyst.thresholds_v, dtype=np.float64)
        self._slopes = np.array(hyst.slopes_f, dtype=np.float64)
        ns = outputs.system.n_states
        p = outputs.transducer
        self._stored_diag = np.zeros(ns)
        self._stored_diag[outputs.state_index('stack_compression')] = 0.5 * p.stiffness_n_per_m
        self._stored_diag[outputs.state_index('stack_velocity')] = 0.5 * p.mass_kg
        self._stored_diag[outputs.state_index('internal_voltage')] = 0.5 * p.capacitance_f
        self._state = np.zeros(ns)
        self._hyst_state = np.zeros(2)
        self._play_state = np.zeros(hyst.n_operators)
        # the mode, the fine segments left after a closing, the operators moving with v_h
        self._mode = np.zeros(3, dtype=np.int64)
        self._detector = np.zeros(5)
        self._last_known: FloatArray | None = None
        self._next_index = 0

    @property
    def samples_done(self) -> int:
        return self._next_index

    def advance(self, known: FloatArray) -> CircuitFrame:
        """Consume the known-input samples ``known`` (shape ``(n, n_known)``), return ``n`` samples."""
        outputs = self.model.outputs
        known = checked_known(known, outputs.known_names[:-1], self._next_index)  # the constant 1 is ours
        known = np.ascontiguousarray(np.hstack([known, np.ones((known.shape[0], 1))]))
        n = known.shape[0]
        ns = outputs.system.n_states
        nf = len(CIRCUIT_FLOWS)
        states = np.empty((n, ns))
        hyst = np.empty((n, 2))
        energy = np.zeros((n, nf))
        dissipated = np.zeros(n)
        stored = np.zeros(n)
        modes = np.zeros(n, dtype=np.int64)
        counts = np.zeros((n, 2))
        start = self._next_index
        first = 0
        if self._last_known is None and n > 0:
            self._state[:] = outputs.initial_state_map @ known[0]
            self._state[-1] = self.model.initial_storage_v
            if self._supply >= 0:  # the sensor node runs if it starts with a charge, else from its first wake
                self._state[self._supply] = 1.0 if self.model.initial_storage_v > 0.0 else 0.0
            states[0] = self._state
            hyst[0] = self._hyst_state
            stored[0] = float(self._stored_diag @ self._state**2)
            modes[0] = self._mode[0]
            self._last_known = known[0].copy()
            first = 1
        if n > first:
            assert self._last_known is not None
            ext = np.ascontiguousarray(np.vstack([self._last_known[None, :], known[first:]]))
            m = self.model
            run_circuit_steps(
                self._phi_t, self._charge, self._forms, self._active, m.guards, m.actions, self._scan,
                self._table_of, self._element_dir, m.constants,
                m.force_row, m.voltage_row, m.clamp_row, ext, self._state, self._hyst_state,
                self._play_state, self._thresholds, self._slopes, self._mode, self._detector,
                self.substeps, self.sample_period_s, self._play_state.size > 0, self._stored_diag,
                states[first:], hyst[first:], energy[first:], dissipated[first:], stored[first:],
                modes[first:], counts[first:],
            )  # fmt: skip
            self._last_known = known[-1].copy()
        self._next_index += n
        return CircuitFrame(
            start_index=start,
            states=states,
            known=known,
            hysteresis_voltage=hyst[:, 0].copy(),
            terminal_charge=hyst[:, 1].copy(),
            energy=energy,
            dissipated=dissipated,
            stored_energy=stored,
            model=outputs,
            modes=modes,
            wakes=counts[:, 0].copy(),
            events=counts[:, 1].copy(),
            circuit=self.model,
        )
