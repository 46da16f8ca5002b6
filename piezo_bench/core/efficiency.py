"""Efficiency of energy harvesting (paper section 3, eq. 12-16; MODEL.md section 5).

- Periodic excitation: ``eta_P = E_ele / E_mec`` with energies per cycle averaged over the
  run's whole cycles (eq. 12); peak powers ``P_hat = max P(t)`` within a cycle (eq. 15),
  averaged over cycles.
- Stochastic excitation: ``eta_NP = P_ele_avg / P_mec_avg`` (eq. 13).

``P_mec = F x'`` and ``P_ele = v_p i_p`` (eq. 14). The *net* mechanical power ``mean(F x')``
closes the energy balance; the *input* power ``mean(max(F x', 0))`` is what flows into the
stack, and both efficiencies are quoted against it. Ideal figures come from the exact
per-step energy integrals of the simulation; measured ones from the measured samples with
Simpson's rule, as in the lab.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .integrate import simpson_integral
from .params import CircuitParams

__all__ = [
    'EfficiencyReport',
    'EnergyBalance',
    'IdealSignals',
    'MeasuredSignals',
    'PowerFigures',
    'RunningReport',
    'circuit_report',
    'cycle_bounds',
    'efficiency_report',
    'energy_balance',
    'ideal_figures',
    'measured_figures',
    'storage_energy_j',
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PowerFigures:
    """Run averages [W] and, for periodic runs, per-cycle energies [J] and peaks [W]."""

    P_ele_W: float
    P_mec_net_W: float
    P_mec_in_W: float
    eta_NP: float
    E_ele_J: float | None = None
    E_mec_in_J: float | None = None
    P_ele_peak_W: float | None = None
    P_mec_peak_W: float | None = None
    eta_P: float | None = None
    cycles: int | None = None

    def to_dict(self) -> dict[str, float | int]:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class EnergyBalance:
    """``E_mec_net = E_ele + E_damping + E_hysteresis + dE_stored`` over a run [J].

    ``relative_residual`` is the residual over the total of what was dissipated or harvested.
    """

    mechanical_net_J: float
    electrical_J: float
    damping_J: float
    hysteresis_J: float
    stored_change_J: float
    residual_J: float
    relative_residual: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class EfficiencyReport:
    """What the efficiency monitor reports: ideal and measured figures and the energy balance."""

    duration_s: float
    samples: int
    period_s: float | None
    ideal: PowerFigures
    measured: PowerFigures | None
    energy_balance: EnergyBalance

    def to_dict(self) -> dict[str, object]:
        return {
            'duration_s': self.duration_s,
            'samples': self.samples,
            'period_s': self.period_s,
            'ideal': self.ideal.to_dict(),
            'measured': None if self.measured is None else self.measured.to_dict(),
            'energy_balance': self.energy_balance.to_dict(),
        }


@dataclass
class IdealSignals:
    """Sampled port powers and the exact energy of each interval ending at a sample.

    ``mechanical_power`` is ``F x'`` and ``electrical_power`` is ``v_p i_p`` at the samples [W]
    (for the peaks); the ``step_*`` arrays are the exact energies of each interval [J].
    """

    sample_period_s: float
    mechanical_power: FloatArray
    electrical_power: FloatArray
    step_mechanical_J: FloatArray
    step_electrical_J: FloatArray
    step_damping_J: FloatArray
    step_hysteresis_J: FloatArray


@dataclass
class MeasuredSignals:
    """Measured (filtered, quantised) force, velocity, voltage and current samples."""

    sample_period_s: float
    force: FloatArray
    velocity: FloatArray
    voltage: FloatArray
    current: FloatArray


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0.0 else math.nan


def cycle_bounds(n_samples: int, sample_period_s: float, period_s: float) -> list[tuple[int, int]]:
    """Sample index pairs ``(first, last)`` of each whole cycle of ``period_s`` in the run."""
    duration = (n_samples - 1) * sample_period_s
    n_cycles = math.floor(duration / period_s + 1e-9)
    edges = [round(c * period_s / sample_period_s) for c in range(n_cycles + 1)]
    return [(edges[c], min(edges[c + 1], n_samples - 1)) for c in range(n_cycles)]


def _with_cycles(
    base: PowerFigures,
    bounds: list[tuple[int, int]],
    electrical_j: list[float],
    mechanical_in_j: list[float],
    electrical_power: FloatArray,
    mechanical_power: FloatArray,
) -> PowerFigures:
    """``base`` with the per-cycle figures: mean energies (eq. 12) and mean peaks (eq. 15)."""
    e_ele = float(np.mean(electrical_j))
    e_in = float(np.mean(mechanical_in_j))
    return replace(
        base,
        E_ele_J=e_ele,
        E_mec_in_J=e_in,
        P_ele_peak_W=float(np.mean([electrical_power[a : b + 1].max() for a, b in bounds])),
        P_mec_peak_W=float(np.mean([mechanical_power[a : b + 1].max() for a, b in bounds])),
        eta_P=_ratio(e_ele, e_in),
        cycles=len(bounds),
    )


def _power_figures(
    electrical_j: float, mechanical_net_j: float, mechanical_in_j: float, duration: float
) -> PowerFigures:
    """Mean powers over ``duration`` from the run's energies, and eta_NP (eq. 13)."""
    p_ele = electrical_j / duration
    p_in = mechanical_in_j / duration
    return PowerFigures(
        P_ele_W=p_ele,
        P_mec_net_W=mechanical_net_j / duration,
        P_mec_in_W=p_in,
        eta_NP=_ratio(p_ele, p_in),
    )


def ideal_figures(signals: IdealSignals, period_s: float | None) -> PowerFigures:
    """Figures from the exact per-step energies (peaks from the sampled powers)."""
    n = signals.mechanical_power.size
    duration = (n - 1) * signals.sample_period_s
    e_mec = np.asarray(signals.step_mechanical_J)
    e_ele = np.asarray(signals.step_electrical_J)
    e_mec_in = np.maximum(e_mec, 0.0)
    base = _power_figures(float(np.sum(e_ele)), float(np.sum(e_mec)), float(np.sum(e_mec_in)), duration)
    if period_s is None:
        return base
    bounds = cycle_bounds(n, signals.sample_period_s, period_s)
    if not bounds:
        return base
    p_mec_t = signals.mechanical_power
    p_ele_t = signals.electrical_power
    # interval i ends at sample i, so a cycle [a, b] owns intervals a+1 .. b
    cum_ele = np.concatenate([[0.0], np.cumsum(e_ele[1:])])
    cum_in = np.concatenate([[0.0], np.cumsum(e_mec_in[1:])])
    e_ele_c = [cum_ele[b] - cum_ele[a] for a, b in bounds]
    e_in_c = [cum_in[b] - cum_in[a] for a, b in bounds]
    return _with_cycles(base, bounds, e_ele_c, e_in_c, p_ele_t, p_mec_t)


def measured_figures(signals: MeasuredSignals, period_s: float | None) -> PowerFigures:
    """Figures from measured samples with Simpson's rule, as the lab computed them."""
    h = signals.sample_period_s
    n = signals.force.size
    duration = (n - 1) * h
    p_mec = signals.force * signals.velocity
    p_in = np.maximum(p_mec, 0.0)
    p_ele = signals.voltage * signals.current
    base = _power_figures(simpson_integral(p_ele, h), simpson_integral(p_mec, h), simpson_integral(p_in, h), duration)
    if period_s is None:
        return base
    bounds = cycle_bounds(n, h, period_s)
    if not bounds:
        return base
    e_ele_c = [simpson_integral(p_ele[a : b + 1], h) for a, b in bounds]
    e_in_c = [simpson_integral(p_in[a : b + 1], h) for a, b in bounds]
    return _with_cycles(base, bounds, e_ele_c, e_in_c, p_ele, p_mec)


def energy_balance(signals: IdealSignals, stored_change_j: float) -> EnergyBalance:
    """Close ``E_mec_net = E_ele + E_damping + E_hysteresis + dE_stored`` over the run."""
    e_mec = float(np.sum(signals.step_mechanical_J))
    e_ele = float(np.sum(signals.step_electrical_J))
    e_damp = float(np.sum(signals.step_damping_J))
    e_hyst = float(np.sum(signals.step_hysteresis_J))
    return _balance(e_mec, e_ele, e_damp, e_hyst, stored_change_j)


def _balance(e_mec: float, e_ele: float, e_damp: float, e_hyst: float, stored_change_j: float) -> EnergyBalance:
    residual = e_mec - (e_ele + e_damp + e_hyst + stored_change_j)
    losses = e_ele + e_damp + e_hyst
    return EnergyBalance(
        mechanical_net_J=e_mec,
        electrical_J=e_ele,
        damping_J=e_damp,
        hysteresis_J=e_hyst,
        stored_change_J=stored_change_j,
        residual_J=residual,
        relative_residual=_ratio(abs(residual), losses),
    )


def efficiency_report(
    ideal: IdealSignals, measured: MeasuredSignals | None, period_s: float | None, stored_energy_j: FloatArray
) -> EfficiencyReport:
    """The whole report of a run: ideal and measured figures and the energy balance.

    ``stored_energy_j`` is the stack's stored energy at every sample [J].
    """
    stored = np.asarray(stored_energy_j, dtype=np.float64)
    return EfficiencyReport(
        duration_s=(stored.size - 1) * ideal.sample_period_s,
        samples=int(stored.size),
        period_s=period_s,
        ideal=ideal_figures(ideal, period_s),
        measured=None if measured is None else measured_figures(measured, period_s),
        energy_balance=energy_balance(ideal, float(stored[-1] - stored[0])),
    )


class _RunningSimpson:
    """`simpson_integral` of a signal that comes in pieces: the composite rule over an even
    number of intervals as they come, the last two or three intervals (the end rule's) kept."""

    def __init__(self, sample_period_s: float) -> None:
        self.h = sample_period_s
        self.total = 0.0
        self.tail = np.zeros(0)

    def add(self, values: FloatArray) -> None:
        buffer = np.concatenate([self.tail, values])
        done = len(buffer) - 3  # samples 0 .. done are integrated now: an even number of intervals
        done -= done % 2
        if done >= 2:
            self.total += simpson_integral(buffer[: done + 1], self.h)
            buffer = buffer[done:]
        self.tail = buffer

    def value(self) -> float:
        return self.total + simpson_integral(self.tail, self.h)


class RunningReport:
    """The `efficiency_report` of an aperiodic run (a road, eq. 13), built piece by piece.

    What a run that keeps no signals needs: the sums of the exact per-step energies, Simpson's
    rule over the measured powers carried across the pieces, and the stack's stored energy at
    the first and the last sample. The figures equal `efficiency_report`'s of the whole run
    to rounding (the sums are taken in another order).
    """

    def __init__(self, sample_period_s: float) -> None:
        self.h = sample_period_s
        self.samples = 0
        self._stored = (math.nan, math.nan)  # at the first and the latest sample
        self._ideal = np.zeros(5)  # mechanical net, mechanical in, electrical, damping, hysteresis [J]
        self._measured: tuple[_RunningSimpson, ...] | None = None  # electrical, mechanical net, mechanical in

    def add(self, ideal: IdealSignals, measured: MeasuredSignals | None, stored_energy_j: FloatArray) -> None:
        """The next consecutive samples of the run."""
        e_mec = np.asarray(ideal.step_mechanical_J)
        flows = (e_mec, np.maximum(e_mec, 0.0), ideal.step_electrical_J, ideal.step_damping_J, ideal.step_hysteresis_J)
        self._ideal += [float(np.sum(f)) for f in flows]
        stored = np.asarray(stored_energy_j, dtype=np.float64)
        self._stored = (stored[0] if self.samples == 0 else self._stored[0], stored[-1])
        self.samples += stored.size
        if measured is not None:
            if self._measured is None:
                self._measured = (_RunningSimpson(self.h), _RunningSimpson(self.h), _RunningSimpson(self.h))
            p_mec = measured.force * measured.velocity
            for running, power in zip(
                self._measured, (measured.voltage * measured.current, p_mec, np.maximum(p_mec, 0.0)), strict=True
            ):
                running.add(power)

    def report(self) -> EfficiencyReport:
        duration = (self.samples - 1) * self.h
        e_mec, e_in, e_ele, e_damp, e_hyst = (float(x) for x in self._ideal)
        measured = None
        if self._measured is not None:
            electrical, mechanical_net, mechanical_in = (running.value() for running in self._measured)
            measured = _power_figures(electrical, mechanical_net, mechanical_in, duration)
        return EfficiencyReport(
            duration_s=duration,
            samples=self.samples,
            period_s=None,
            ideal=_power_figures(e_ele, e_mec, e_in, duration),
            measured=measured,
            energy_balance=_balance(e_mec, e_ele, e_damp, e_hyst, float(self._stored[1] - self._stored[0])),
        )


def circuit_report(
    params: CircuitParams,
    duration_s: float,
    electrical_j: float,
    dc_load_j: float,
    diodes_j: float,
    switch_j: float,
    storage_change_j: float,
    inductor_change_j: float,
    storage_voltage_v: float,
    sensor_wakes: float,
) -> dict[str, object]:
    """The report's ``circuit`` object: parameters, powers, losses and the circuit's balance.

    ``P_into_storage_W`` is what passed the rectifier (or converter) into the storage node:
    the DC load's share plus the storage's gain; with a battery it is all ``P_dc_load_W``.
    """
    into_storage = dc_load_j + storage_change_j
    residual = electrical_j - (dc_load_j + diodes_j + switch_j + storage_change_j + inductor_change_j)
    scale = abs(dc_load_j) + abs(diodes_j) + abs(switch_j) + abs(storage_change_j) + abs(inductor_change_j)
    per_s = 1.0 / duration_s if duration_s > 0.0 else math.nan
    return {
        'name': params.circuit,
        'parameters': params.used_fields(),
        'P_into_storage_W': into_storage * per_s,
        'P_dc_load_W': dc_load_j * per_s,
        'P_diodes_W': diodes_j * per_s,
        'P_switch_W': switch_j * per_s,
        'storage_voltage_V': storage_voltage_v,
        'sensor_wakes': round(sensor_wakes),
        'sensor_wakes_per_min': sensor_wakes * 60.0 * per_s,
        'energy_balance': {
            'electrical_J': electrical_j,
            'dc_load_J': dc_load_j,
            'diodes_J': diodes_j,
            'switch_J': switch_j,
            'storage_change_J': storage_change_j,
            'inductor_change_J': inductor_change_j,
            'residual_J': residual,
            'relative_residual': abs(residual) / scale if scale > 0.0 else 0.0,
        },
    }


def storage_energy_j(params: CircuitParams, storage_voltage_v: FloatArray | float) -> FloatArray:
    """Energy in the storage capacitor [J] (0 for a battery: what it takes is the DC load's)."""
    v = np.asarray(storage_voltage_v, dtype=np.float64)
    return np.zeros_like(v) if params.holds_voltage else 0.5 * params.storage_f * v**2
