"""The resistive harvesting load (MODEL.md section 2) and the circuits' port law (section 8).

``i_p = v_p / R_load``; harvested power ``v_p^2 / R_load``. The load is described to the
transducer by its port law ``i_p = G v_p`` so that the stack can close its electrical port
with it inside every step; the load itself then computes its current and energy from the
voltage it sees.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from .params import CircuitParams, LoadParams

__all__ = ['EnergyIntegrator', 'HarvestFrame', 'ResistiveLoad', 'law_of', 'port_current', 'port_current_scale']

FloatArray = NDArray[np.float64]


@dataclass
class HarvestFrame:
    """Current [A], power [W] and cumulative harvested energy [J] at each voltage sample."""

    current: FloatArray
    power: FloatArray
    energy: FloatArray


class EnergyIntegrator:
    """Cumulative energy [J] of a power sampled frame after frame, by the trapezoidal rule."""

    def __init__(self, sample_period_s: float) -> None:
        self.sample_period_s = sample_period_s
        self.energy_j = 0.0
        self._last_power: float | None = None

    def add(self, power: FloatArray) -> FloatArray:
        """The energy at each sample of the next frame of ``power`` [W]."""
        if not power.size:
            return np.zeros(0)
        previous = power[0] if self._last_power is None else self._last_power
        steps = 0.5 * (np.concatenate([[previous], power[:-1]]) + power) * self.sample_period_s
        energy = self.energy_j + np.cumsum(steps)
        self.energy_j = float(energy[-1])
        self._last_power = float(power[-1])
        return np.asarray(energy, dtype=np.float64)


class ResistiveLoad:
    """A resistor on the leads; integrates the harvested energy with the trapezoidal rule."""

    def __init__(self, params: LoadParams, sample_period_s: float) -> None:
        self.params = params
        self.sample_period_s = sample_period_s
        self.integrator = EnergyIntegrator(sample_period_s)

    @property
    def conductance_s(self) -> float:
        """The port law the transducer closes its electrical port with: ``i_p = G v_p``."""
        return self.params.conductance_s

    @property
    def energy_j(self) -> float:
        return self.integrator.energy_j

    def consume(self, voltage: FloatArray) -> HarvestFrame:
        """Current drawn and power dissipated for each terminal-voltage sample."""
        v = np.asarray(voltage, dtype=np.float64)
        current = self.conductance_s * v
        power = current * v
        return HarvestFrame(current=current, power=power, energy=self.integrator.add(power))


def port_current(
    params: CircuitParams, mode: FloatArray, voltage: FloatArray, storage_voltage: FloatArray, inductor: FloatArray
) -> FloatArray:
    """The circuit's port law at sample instants: ``i_p`` from its mode and state (MODEL.md 8).

    Mode 0: blocked (0); 1 / 2: the bridge conducting, ``(v_p -+ (V_s + 2 V_D)) / (2 R_on)``;
    3 / 4: the inductor ring, ``i_L``; 5-8 (the parallel SSHI): both, the ring's ``i_L`` and the
    bridge beside it conducting with ``v_p > 0`` (5, 7) or ``< 0`` (6, 8). This is what the
    harvester holds the transducer's current to, frame by frame.
    """
    m = np.asarray(mode).astype(np.int64)
    v = np.asarray(voltage, dtype=np.float64)
    clamp = np.asarray(storage_voltage, dtype=np.float64) + 2.0 * params.diode_drop_v
    r = 2.0 * params.diode_resistance_ohm
    inductor = np.asarray(inductor, dtype=np.float64)
    current = np.zeros_like(v)
    current = np.where(m == 1, (v - clamp) / r, current)
    current = np.where(m == 2, (v + clamp) / r, current)
    current = np.where((m == 3) | (m == 4), inductor, current)
    current = np.where((m == 5) | (m == 7), inductor + (v - clamp) / r, current)
    return np.asarray(np.where((m == 6) | (m == 8), inductor + (v + clamp) / r, current), dtype=np.float64)


def port_current_scale(
    params: CircuitParams, mode: FloatArray, voltage: FloatArray, storage_voltage: FloatArray, inductor: FloatArray
) -> float:
    """The size of what `port_current` is computed from, over a frame: the scale of its rounding.

    A conducting bridge's current is the small difference of two large voltages over ``2 R_on``
    (on a 20 V battery, ``v_p`` sits microvolts above the clamp): its rounding is relative to
    ``(|v_p| + V_s + 2 V_D) / (2 R_on)``, not to the current. In a ring it is ``|i_L|``.
    """
    m = np.asarray(mode).astype(np.int64)
    clamp = np.abs(np.asarray(storage_voltage, dtype=np.float64)) + 2.0 * params.diode_drop_v
    terms = (np.abs(np.asarray(voltage, dtype=np.float64)) + clamp) / (2.0 * params.diode_resistance_ohm)
    ring = np.abs(np.asarray(inductor, dtype=np.float64))
    sizes = np.where((m == 1) | (m == 2), terms, np.where(m >= 5, terms + ring, np.where(m >= 3, ring, 0.0)))
    return float(np.max(sizes, initial=0.0))


def law_of(params: CircuitParams) -> dict[str, float | str]:
    """The circuit's port law as ``/load/law`` announces it: every parameter, SI units."""
    return dict(asdict(params))
