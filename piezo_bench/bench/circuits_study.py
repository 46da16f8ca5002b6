"""`piezo-bench circuits [--quick] [--out DIR]`: every interface circuit at its own optimum.

Each circuit of MODEL.md section 8 is set to its best load by a bounded 1-D search (golden
section on the logarithm): the resistor's resistance, the battery voltage of the bridge and
the SSHIs; SECE's power does not depend on its load, so it charges a battery at
`SECE_BATTERY_V`. The runs are the in-process engine's, hysteresis on: the UTM sine grid of
Tables 3-4 (steady state: the second half of the run) and roads A-E at 50 km/h. The table
gives the harvested power (into the battery or the resistor), eta against P_mec,in and the
gain over the paper's 51.43 kOhm resistor; beside the UTM cells, the closed forms of
MODEL.md section 8 (ideal diodes, no hysteresis) at their optimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..core.params import CircuitParams, TransducerParams

__all__ = ['CircuitCase', 'closed_form_optimum_w', 'golden_section_max', 'optimise', 'run_circuits']

PAPER_LOAD_OHM = 51.43e3
SECE_BATTERY_V = 5.0
#: Search ranges of the load, by circuit: resistance [Ohm] or battery voltage [V].
SEARCH_RANGES: dict[str, tuple[float, float]] = {
    'resistive': (1e3, 1e6),
    'bridge': (0.2, 50.0),
    'sshi_parallel': (0.5, 200.0),
    'sshi_series': (0.2, 50.0),
}
CIRCUIT_ORDER = ('resistive', 'bridge', 'sshi_parallel', 'sshi_series', 'sece')
GRID_FORCES_KN = (0.5, 0.75, 1.0, 1.25, 1.5)
GRID_FREQUENCIES_HZ = (1.0, 2.0, 3.0, 4.0, 5.0)
ROAD_CLASSES = 'ABCDE'


def golden_section_max(f: Callable[[float], float], lo: float, hi: float, iterations: int) -> tuple[float, float]:
    """``(x, f(x))`` at the maximum of a unimodal ``f`` on ``[lo, hi]``, searched on ``log x``."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = math.log(lo), math.log(hi)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = f(math.exp(c)), f(math.exp(d))
    for _ in range(iterations):
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = f(math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = f(math.exp(d))
    return (math.exp(c), fc) if fc >= fd else (math.exp(d), fd)


@dataclass(frozen=True)
class CircuitCase:
    """One cell: a circuit on the UTM sine (``force_kn``, ``frequency_hz``) or on a road class."""

    circuit: str
    scenario: str
    force_kn: float = 1.0
    frequency_hz: float = 2.0
    road_class: str = 'C'
    cycles: int = 10
    duration_s: float = 60.0
    circuit_options: dict[str, float] = field(default_factory=dict)
    stack: TransducerParams | None = None

    def params(self, load: float) -> CircuitParams:
        """The circuit with its load set: a resistance [Ohm] or a battery voltage [V]."""
        base = CircuitParams(circuit=self.circuit, **self.circuit_options)  # type: ignore[arg-type]
        if self.circuit == 'resistive':
            return replace(base, resistance_ohm=load)
        return replace(base, dc_load='battery', battery_v=load)

    def harvest(self, load: float) -> tuple[float, float]:
        """``(harvested power [W], P_mec,in [W])`` with the load ``load``, at steady state on the UTM."""
        from ..core import RoadParams, SineExcitation, simulate_road, simulate_utm

        circuit = self.params(load)
        if self.scenario == 'utm':
            result = simulate_utm(
                SineExcitation(self.force_kn * 1e3, self.frequency_hz),
                self.cycles / self.frequency_hz,
                transducer=self.stack,
                circuit=circuit,
                daq=None,
            )
            half = result.signals['time'] >= 0.5 * result.duration_s
            column = 'step_electrical_J' if circuit.is_resistive else 'step_dc_load_J'
            seconds = float(half.sum()) * result.sample_period_s
            mech = result.signals['step_mechanical_J'][half]
            return float(result.signals[column][half].sum()) / seconds, float(mech.clip(min=0.0).sum()) / seconds
        road = RoadParams(road_class=self.road_class, speed_m_per_s=50.0 / 3.6)
        result = simulate_road(road, self.duration_s, transducer=self.stack, circuit=circuit)
        assert result.circuit is not None
        return float(result.circuit['P_dc_load_W']), result.report.ideal.P_mec_in_W  # type: ignore[arg-type]


@dataclass
class Optimum:
    case: CircuitCase
    load: float
    power_w: float
    p_mec_in_w: float
    paper_power_w: float
    curve: list[tuple[float, float]]


def optimise(case: CircuitCase, iterations: int = 16) -> Optimum:
    """The case's circuit at its best load, beside the paper's 51.43 kOhm resistor."""
    curve: list[tuple[float, float]] = []
    mech: dict[float, float] = {}

    def power(load: float) -> float:
        p, p_in = case.harvest(load)
        curve.append((load, p))
        mech[load] = p_in
        return p

    if case.circuit == 'sece':
        load, best = SECE_BATTERY_V, power(SECE_BATTERY_V)
    else:
        lo, hi = SEARCH_RANGES[case.circuit]
        load, best = golden_section_max(power, lo, hi, iterations)
    paper = replace(case, circuit='resistive', circuit_options={}).harvest(PAPER_LOAD_OHM)[0]
    return Optimum(case, load, best, mech[load], paper, sorted(curve))


def closed_form_optimum_w(circuit: str, force_kn: float, frequency_hz: float, stack: TransducerParams) -> float:
    """MODEL.md section 8's optimum power at the UTM's sine (ideal diodes, no hysteresis) [W]."""
    from ..core.utm import SineExcitation

    sine = SineExcitation(force_kn * 1e3, frequency_hz)
    c_f = stack.capacitance_f + stack.coupling_n_per_v**2 / stack.stiffness_n_per_m
    q_a = stack.coupling_n_per_v / stack.stiffness_n_per_m * 0.5 * (sine.max_force_n - sine.min_force_n)
    omega = 2.0 * math.pi * frequency_hz
    gamma, eta_c = CircuitParams.gamma, CircuitParams.conversion_efficiency
    bridge = frequency_hz * q_a**2 / c_f
    return {
        'resistive': omega * q_a**2 / (4.0 * c_f),
        'bridge': bridge,
        'sshi_parallel': 2.0 * frequency_hz * q_a**2 / (c_f * (1.0 - gamma)),
        'sshi_series': (1.0 + gamma) / (1.0 - gamma) * bridge,
        'sece': 4.0 * eta_c * frequency_hz * q_a**2 / c_f,
    }[circuit]


def _cases(quick: bool) -> list[CircuitCase]:
    forces, freqs = ((1.0,), (1.0, 2.0, 5.0)) if quick else (GRID_FORCES_KN, GRID_FREQUENCIES_HZ)
    cases = [
        CircuitCase(circuit, 'utm', force_kn=force, frequency_hz=f, cycles=6 if quick else 10)
        for circuit in CIRCUIT_ORDER
        for force in forces
        for f in freqs
    ]
    cases += [
        CircuitCase(circuit, 'road', road_class=c, duration_s=10.0 if quick else 60.0)
        for circuit in CIRCUIT_ORDER
        for c in ROAD_CLASSES
    ]
    return cases


def _optimise_quick(case: CircuitCase) -> Optimum:
    return optimise(case, iterations=10)


def _optimise_full(case: CircuitCase) -> Optimum:
    return optimise(case, iterations=16)


def run_circuits(quick: bool, out: Path | None, workers: int | None = None) -> str:
    """The whole study: the table as text, and the plots under ``out``."""
    cases = _cases(quick)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        optima = list(pool.map(_optimise_quick if quick else _optimise_full, cases))
    stack = TransducerParams()
    lines = [
        'Interface circuits at their own optimum (MODEL.md section 8; in-process engine, hysteresis on)',
        'load: R [kOhm] for the resistor, battery voltage [V] otherwise; gain: over the 51.43 kOhm resistor;',
        'closed form: the optimum power of MODEL.md section 8 (ideal diodes, no hysteresis)',
        '',
        f'{"circuit":<14} {"case":<16} {"load":>9} {"P (mW)":>9} {"eta (%)":>8} {"gain":>6} {"closed (mW)":>12}',
    ]
    for o in optima:
        c = o.case
        where = (
            f'UTM {c.force_kn:g} kN {c.frequency_hz:g} Hz' if c.scenario == 'utm' else f'road {c.road_class} 50 km/h'
        )
        load = f'{o.load / 1e3:.2f}k' if c.circuit == 'resistive' else f'{o.load:.2f} V'
        eta = 100.0 * o.power_w / o.p_mec_in_w if o.p_mec_in_w > 0 else math.nan
        closed = (
            f'{closed_form_optimum_w(c.circuit, c.force_kn, c.frequency_hz, stack) * 1e3:12.4f}'
            if c.scenario == 'utm'
            else f'{"-":>12}'
        )
        gain = o.power_w / o.paper_power_w if o.paper_power_w > 0 else math.nan
        lines.append(f'{c.circuit:<14} {where:<16} {load:>9} {o.power_w * 1e3:9.4f} {eta:8.2f} {gain:6.2f} {closed}')
    if out is not None:
        lines.append(_plots(optima, out))
    return '\n'.join(lines)


def _plots(optima: list[Optimum], out: Path) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for o in optima:  # power against load, at the grid's middle cell
        c = o.case
        if c.scenario == 'utm' and (c.force_kn, c.frequency_hz) == (1.0, 2.0) and len(o.curve) > 1:
            ax = axes[0] if c.circuit == 'resistive' else axes[1]
            loads, powers = zip(*o.curve, strict=True)
            ax.semilogx(loads, [p * 1e3 for p in powers], 'o-', label=c.circuit)
    axes[0].set(xlabel='R [Ohm]', ylabel='P [mW]', title='resistor, UTM 1 kN 2 Hz')
    axes[1].set(xlabel='battery voltage [V]', ylabel='P [mW]', title='circuits, UTM 1 kN 2 Hz')
    for ax in axes:
        ax.grid(True, which='both', alpha=0.3)
        ax.legend()
    fig.tight_layout()
    power_png = out / 'circuits_power_vs_load.png'
    fig.savefig(power_png, dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / len(CIRCUIT_ORDER)
    for i, circuit in enumerate(CIRCUIT_ORDER):
        gains = [
            next((o.power_w / o.paper_power_w for o in optima if o.case == _road(optima, circuit, c)), math.nan)
            for c in ROAD_CLASSES
        ]
        ax.bar([k + i * width for k in range(len(ROAD_CLASSES))], gains, width, label=circuit)
    ax.set_xticks([k + 0.4 - width / 2 for k in range(len(ROAD_CLASSES))], list(ROAD_CLASSES))
    ax.set(xlabel='ISO 8608 class (50 km/h)', ylabel='gain over 51.43 kOhm', title='gain per road class')
    ax.legend(fontsize=8)
    fig.tight_layout()
    gain_png = out / 'circuits_gain_per_road.png'
    fig.savefig(gain_png, dpi=120)
    plt.close(fig)
    return f'plots: {power_png}, {gain_png}'


def _road(optima: list[Optimum], circuit: str, road_class: str) -> Any:
    for o in optima:
        if o.case.scenario == 'road' and o.case.circuit == circuit and o.case.road_class == road_class:
            return o.case
    return None
