"""Model parameters as frozen, validated dataclasses (SI units throughout).

Defaults are the paper's: Table 5 (PE transducer), Table 6 (ISO 8608 road classes),
Table 7 (quarter car), section 4.1 (load set and measurement chain), with the
conventions fixed by ``shared/spec/MODEL.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from .errors import (
    ParameterError,
    require_finite,
    require_non_negative,
    require_positive,
)

__all__ = [
    'CIRCUITS',
    'DC_LOADS',
    'LAB_LOADS_OHM',
    'ROAD_CLASS_S0_M3',
    'CircuitParams',
    'DaqParams',
    'HysteresisParams',
    'LoadParams',
    'QuarterCarParams',
    'RoadParams',
    'TransducerParams',
    'scalar_fields',
]

#: ISO 8608 class means of the displacement PSD at n0 = 1/(2 pi) cycles/m [m^3] (Table 6, extended F-H).
ROAD_CLASS_S0_M3: dict[str, float] = {
    'A': 4e-6,
    'B': 16e-6,
    'C': 64e-6,
    'D': 256e-6,
    'E': 1024e-6,
    'F': 4096e-6,
    'G': 16384e-6,
    'H': 65536e-6,
}

#: The circuits of MODEL.md section 8.
CIRCUITS: tuple[str, ...] = ('resistive', 'bridge', 'sshi_parallel', 'sshi_series', 'sece')
#: What drains the storage capacitor.
DC_LOADS: tuple[str, ...] = ('battery', 'resistor', 'sensor')
#: The three load resistors of the lab (section 4.1) [Ohm].
LAB_LOADS_OHM: tuple[float, ...] = (51.43e3, 97.78e3, 143.8e3)


def _check_all_finite(obj: object) -> None:
    for item in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, item.name)
        if isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)):
            require_finite(item.name, value)


@dataclass(frozen=True)
class HysteresisParams:
    """Prandtl-Ishlinskii play-operator hysteresis of the electrical port (eq. 10-11).

    ``q_p = sum_j w_j * P_{r_j}[v_h]``: ``thresholds_v`` are the play half-widths ``r_j`` [V],
    ``slopes_f`` the weights ``w_j`` [F] (Table 5, units as read by MODEL.md section 1).
    An empty tuple means no hysteresis element (``v_h = 0``, the linear LPEM).
    """

    thresholds_v: tuple[float, ...] = (0.094, 0.213, 0.584)
    slopes_f: tuple[float, ...] = (1.2e-6, 0.8e-6, 2.3e-6)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'thresholds_v', tuple(float(v) for v in self.thresholds_v))
        object.__setattr__(self, 'slopes_f', tuple(float(v) for v in self.slopes_f))
        if len(self.thresholds_v) != len(self.slopes_f):
            msg = (
                f'hysteresis thresholds_v and slopes_f must have equal length, got '
                f'{len(self.thresholds_v)} and {len(self.slopes_f)}'
            )
            raise ParameterError(msg)
        for j, (r, w) in enumerate(zip(self.thresholds_v, self.slopes_f, strict=True)):
            require_non_negative(f'hysteresis threshold r_{j + 1} [V]', r)
            require_non_negative(f'hysteresis slope w_{j + 1} [F]', w)
        if self.thresholds_v and sum(self.slopes_f) <= 0.0:
            msg = (
                'hysteresis slopes_f must not all be zero: with every w_j = 0 the element blocks '
                'all current; use an empty operator list for no hysteresis'
            )
            raise ParameterError(msg)

    @property
    def enabled(self) -> bool:
        """Whether there is a hysteresis element at all."""
        return len(self.thresholds_v) > 0

    @property
    def n_operators(self) -> int:
        """Number of play operators."""
        return len(self.thresholds_v)

    @classmethod
    def disabled(cls) -> HysteresisParams:
        """No hysteresis element: the electrical port is the linear LPEM."""
        return cls(thresholds_v=(), slopes_f=())


@dataclass(frozen=True)
class TransducerParams:
    """Lumped-parameter electromechanical model of the PE stack (Table 5, eq. 3-9)."""

    mass_kg: float = 0.0158
    damping_n_s_per_m: float = 885.6
    stiffness_n_per_m: float = 2.596e8
    capacitance_f: float = 3.2e-6
    coupling_n_per_v: float = 10.698
    hysteresis: HysteresisParams = field(default_factory=HysteresisParams)

    def __post_init__(self) -> None:
        _check_all_finite(self)
        require_positive('mass_kg', self.mass_kg)
        require_non_negative('damping_n_s_per_m', self.damping_n_s_per_m)
        require_positive('stiffness_n_per_m', self.stiffness_n_per_m)
        require_positive('capacitance_f', self.capacitance_f)
        require_non_negative('coupling_n_per_v', self.coupling_n_per_v)

    @property
    def open_circuit_stiffness_n_per_m(self) -> float:
        """Stiffness with open leads, ``k + T^2 / C``."""
        return self.stiffness_n_per_m + self.coupling_n_per_v**2 / self.capacitance_f

    @property
    def free_capacitance_f(self) -> float:
        """Capacitance seen at the leads under a constant force, ``C + T^2 / k``."""
        return self.capacitance_f + self.coupling_n_per_v**2 / self.stiffness_n_per_m

    @property
    def natural_frequency_hz(self) -> float:
        """Undamped mechanical mode ``sqrt(k / m) / (2 pi)`` (about 20 kHz)."""
        return math.sqrt(self.stiffness_n_per_m / self.mass_kg) / (2.0 * math.pi)


@dataclass(frozen=True)
class LoadParams:
    """Resistive harvesting load (MODEL.md section 2); ``math.inf`` is an open circuit."""

    resistance_ohm: float = 51.43e3

    def __post_init__(self) -> None:
        value = self.resistance_ohm
        if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
            msg = f'resistance_ohm must be a number, got {value!r}'
            raise ParameterError(msg)
        if value <= 0.0:
            msg = f'resistance_ohm must be > 0, got {value!r}'
            raise ParameterError(msg)

    @property
    def conductance_s(self) -> float:
        """The load's port law ``i_p = G v_p``: ``G = 1 / R`` [S] (0 for an open circuit)."""
        return 0.0 if math.isinf(self.resistance_ohm) else 1.0 / self.resistance_ohm


@dataclass(frozen=True)
class CircuitParams:
    """An interface circuit with its storage and DC load (MODEL.md section 8; SI units).

    ``resistive`` uses ``resistance_ohm`` only; the others use the storage, the DC load
    (``dc_load``: ``battery`` held at ``battery_v``, ``resistor`` ``dc_load_ohm``, or the
    ``sensor`` node) and the non-idealities they name. The sensor node draws its quiescent
    current while it runs: from the start if ``C_s`` starts charged, else from its first
    wake; an empty ``C_s`` browns it out until it wakes again.
    """

    circuit: str = 'resistive'
    resistance_ohm: float = 51.43e3
    storage_f: float = 100e-6
    initial_storage_v: float = 0.0
    dc_load: str = 'resistor'
    battery_v: float = 0.0
    dc_load_ohm: float = 100e3
    sensor_on_v: float = 3.0
    sensor_burst_j: float = 100e-6
    sensor_quiescent_a: float = 2e-6
    diode_drop_v: float = 0.2
    diode_resistance_ohm: float = 1.0
    gamma: float = 0.75
    inversion_inductance_h: float = 47e-3
    conversion_efficiency: float = 0.8
    min_swing_n: float = 0.0

    def __post_init__(self) -> None:
        if self.circuit not in CIRCUITS:
            msg = f'unknown circuit {self.circuit!r} (known: {", ".join(CIRCUITS)})'
            raise ParameterError(msg)
        if self.dc_load not in DC_LOADS:
            msg = f'unknown dc_load {self.dc_load!r} (known: {", ".join(DC_LOADS)})'
            raise ParameterError(msg)
        if not (isinstance(self.resistance_ohm, (int, float)) and self.resistance_ohm > 0.0):  # inf: open leads
            msg = f'resistance_ohm must be > 0, got {self.resistance_ohm!r}'
            raise ParameterError(msg)
        for name in ('storage_f', 'dc_load_ohm', 'diode_resistance_ohm', 'inversion_inductance_h'):
            require_positive(name, getattr(self, name))
        for name in ('initial_storage_v', 'diode_drop_v', 'min_swing_n', 'sensor_quiescent_a'):
            require_non_negative(name, getattr(self, name))
        require_finite('gamma', self.gamma)
        if not 0.0 <= self.gamma < 1.0:
            msg = f'gamma (inversion factor) must be in [0, 1), got {self.gamma!r}'
            raise ParameterError(msg)
        if self.circuit == 'sshi_series' and self.gamma == 0.0:
            msg = 'gamma = 0 (a discharge without inversion) has no series SSHI ring: give gamma in (0, 1)'
            raise ParameterError(msg)
        require_finite('conversion_efficiency', self.conversion_efficiency)
        if not 0.0 < self.conversion_efficiency <= 1.0:
            msg = f'conversion_efficiency must be in (0, 1], got {self.conversion_efficiency!r}'
            raise ParameterError(msg)
        require_non_negative('battery_v', self.battery_v)
        if self.dc_load == 'battery' and self.battery_v <= 0.0:
            msg = f'dc_load battery needs battery_v > 0, got {self.battery_v!r}'
            raise ParameterError(msg)
        if self.dc_load != 'battery' and self.battery_v != 0.0:
            msg = f'battery_v = {self.battery_v!r} V is given, but the DC load is {self.dc_load!r}, not a battery'
            raise ParameterError(msg)
        if self.dc_load == 'sensor':
            require_positive('sensor_on_v', self.sensor_on_v)
            require_positive('sensor_burst_j', self.sensor_burst_j)
            full = 0.5 * self.storage_f * self.sensor_on_v**2
            if self.sensor_burst_j >= full:
                msg = (
                    f'sensor_burst_j = {self.sensor_burst_j!r} J is not below the storage energy at '
                    f'sensor_on_v, {full:.4g} J: the sensor node could never wake'
                )
                raise ParameterError(msg)

    @property
    def is_resistive(self) -> bool:
        return self.circuit == 'resistive'

    @property
    def holds_voltage(self) -> bool:
        """``V_s`` is held (a battery): the closed forms' case."""
        return self.dc_load == 'battery'

    def used_fields(self) -> dict[str, float | str]:
        """The parameters this circuit uses, by name (what its report and its law show)."""
        if self.is_resistive:
            return {'circuit': self.circuit, 'resistance_ohm': self.resistance_ohm}
        names = ['circuit', 'dc_load']
        if self.dc_load == 'battery':
            names.append('battery_v')
        else:
            names += ['storage_f', 'initial_storage_v']
            names += ['dc_load_ohm'] if self.dc_load == 'resistor' else []
            names += ['sensor_on_v', 'sensor_burst_j', 'sensor_quiescent_a'] if self.dc_load == 'sensor' else []
        if self.circuit != 'sece':
            names += ['diode_drop_v', 'diode_resistance_ohm']
        if self.circuit in ('sshi_parallel', 'sshi_series'):
            names += ['gamma', 'inversion_inductance_h', 'min_swing_n']
        if self.circuit == 'sece':
            names += ['inversion_inductance_h', 'conversion_efficiency', 'min_swing_n']
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True)
class QuarterCarParams:
    """Quarter car with the stack in the strut (Table 7, MODEL.md section 6)."""

    unsprung_mass_kg: float = 50.0
    sprung_mass_kg: float = 450.0
    tyre_stiffness_n_per_m: float = 200e3
    spring_stiffness_n_per_m: float = 50e3
    tyre_damping_n_s_per_m: float = 1400.0
    strut_damping_n_s_per_m: float = 5000.0

    def __post_init__(self) -> None:
        _check_all_finite(self)
        require_positive('unsprung_mass_kg', self.unsprung_mass_kg)
        require_positive('sprung_mass_kg', self.sprung_mass_kg)
        require_positive('tyre_stiffness_n_per_m', self.tyre_stiffness_n_per_m)
        require_positive('spring_stiffness_n_per_m', self.spring_stiffness_n_per_m)
        require_non_negative('tyre_damping_n_s_per_m', self.tyre_damping_n_s_per_m)
        require_non_negative('strut_damping_n_s_per_m', self.strut_damping_n_s_per_m)


@dataclass(frozen=True)
class RoadParams:
    """ISO 8608 road (paper eq. 20-22, MODEL.md section 7).

    ``s0_m3`` overrides the class mean when given. ``waviness`` is the exponent ``w`` of
    ``G_d(n) = S0 (n / n0)^-w`` (ISO default 2, the paper's first-order filter).
    """

    road_class: str = 'C'
    s0_m3: float | None = None
    waviness: float = 2.0
    speed_m_per_s: float = 50.0 / 3.6
    cutoff_cycles_per_m: float = 0.011
    seed: int = 1
    sample_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        road_class = str(self.road_class).upper()
        object.__setattr__(self, 'road_class', road_class)
        if self.s0_m3 is None and road_class not in ROAD_CLASS_S0_M3:
            msg = f'road_class must be one of {"".join(ROAD_CLASS_S0_M3)}, got {self.road_class!r}'
            raise ParameterError(msg)
        if self.s0_m3 is not None:
            require_positive('s0_m3', self.s0_m3)
        require_positive('waviness', self.waviness)
        if not 0.5 <= self.waviness <= 4.0:
            msg = f'waviness must lie in [0.5, 4.0], got {self.waviness!r}'
            raise ParameterError(msg)
        require_positive('speed_m_per_s', self.speed_m_per_s)
        require_positive('cutoff_cycles_per_m', self.cutoff_cycles_per_m)
        require_positive('sample_rate_hz', self.sample_rate_hz)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            msg = f'seed must be a non-negative integer, got {self.seed!r}'
            raise ParameterError(msg)

    @property
    def roughness_s0_m3(self) -> float:
        """``S0``: the displacement PSD at ``n0`` [m^3]."""
        return ROAD_CLASS_S0_M3[self.road_class] if self.s0_m3 is None else float(self.s0_m3)


@dataclass(frozen=True)
class DaqParams:
    """dSpace MicroLabBox emulation (MODEL.md section 4, paper section 4.1-4.2)."""

    sample_rate_hz: float = 1000.0
    adc_bits: int = 16
    adc_range_v: float = 10.0
    force_range_n: float = 25e3
    stroke_range_m: float = 2e-3
    voltage_gain: float = 1.0
    shunt_ohm: float = 100.0
    sense_gain: float = 50.0
    filter_order: int = 3
    filter_cutoff_hz: float = 100.0
    noise_v: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_all_finite(self)
        require_positive('sample_rate_hz', self.sample_rate_hz)
        if not isinstance(self.adc_bits, int) or not 2 <= self.adc_bits <= 32:
            msg = f'adc_bits must be an integer in [2, 32], got {self.adc_bits!r}'
            raise ParameterError(msg)
        require_positive('adc_range_v', self.adc_range_v)
        require_positive('force_range_n', self.force_range_n)
        require_positive('stroke_range_m', self.stroke_range_m)
        require_positive('voltage_gain', self.voltage_gain)
        require_positive('shunt_ohm', self.shunt_ohm)
        require_positive('sense_gain', self.sense_gain)
        if not isinstance(self.filter_order, int) or not 1 <= self.filter_order <= 8:
            msg = f'filter_order must be an integer in [1, 8], got {self.filter_order!r}'
            raise ParameterError(msg)
        require_positive('filter_cutoff_hz', self.filter_cutoff_hz)
        if self.filter_cutoff_hz >= self.sample_rate_hz / 2.0:
            msg = (
                f'filter_cutoff_hz must be below the Nyquist frequency '
                f'{self.sample_rate_hz / 2.0} Hz, got {self.filter_cutoff_hz!r}'
            )
            raise ParameterError(msg)
        require_non_negative('noise_v', self.noise_v)

    @property
    def adc_lsb_v(self) -> float:
        """One ADC step over the full span ``2 * adc_range_v`` [V]."""
        return float(2.0 * self.adc_range_v / 2.0**self.adc_bits)


def scalar_fields(params: object) -> dict[str, float | int | str]:
    """The scalar (int, float, str) fields of a parameter dataclass, by name."""
    out: dict[str, float | int | str] = {}
    for item in fields(params):  # type: ignore[arg-type]
        value = getattr(params, item.name)
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            out[item.name] = value
    return out
