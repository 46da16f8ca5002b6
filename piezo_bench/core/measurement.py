"""Emulation of the lab's measurement chain (paper section 4.1-4.2; MODEL.md section 4).

Each sensor maps its quantity onto the +-10 V input of a 16-bit ADC sampled at 1 kHz:

=========  ===================================  ==========================
channel    sensor                               scale onto +-10 V
=========  ===================================  ==========================
force      load cell, +-25 kN                   2.5 kN/V   (LSB 0.76 N)
stroke     laser, 2 mm range over the full span 0.1 mm/V   (LSB 0.03 um)
voltage    unity-gain buffer (AD8510)           1 V/V      (LSB 0.31 mV)
current    100 Ohm shunt, x50 INA213            5 kOhm: v_sense = 50 * 100 Ohm * i_p
=========  ===================================  ==========================

Velocity is the backward difference of the sampled stroke, low-passed by a causal
3rd-order 100 Hz Butterworth; the force passes the same filter, so both carry the same lag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .iir import butterworth_lowpass, filter_df2t, frequency_response, step_steady_state
from .integrate import simpson_integral
from .params import DaqParams

__all__ = ['MeasuredFrame', 'MeasurementChain', 'quantise', 'simpson_integral']

FloatArray = NDArray[np.float64]

CHANNELS: tuple[str, ...] = ('force', 'stroke', 'voltage', 'sense')


def quantise(volts: FloatArray, params: DaqParams) -> tuple[FloatArray, int]:
    """ADC: round to the nearest code of ``adc_bits`` over ``+-adc_range_v``; count saturated samples."""
    lsb = params.adc_lsb_v
    half = 2 ** (params.adc_bits - 1)
    codes = np.round(np.asarray(volts, dtype=np.float64) / lsb)
    clipped = int(np.count_nonzero((codes < -half) | (codes > half - 1)))
    return np.clip(codes, -half, half - 1) * lsb, clipped


@dataclass
class MeasuredFrame:
    """Signals as the lab's DAQ reports them, in SI units, and each ADC channel's saturations."""

    force: FloatArray
    displacement: FloatArray
    velocity: FloatArray
    voltage: FloatArray
    current: FloatArray
    sense_voltage: FloatArray
    clipped: dict[str, int]


class MeasurementChain:
    """Streaming DAQ: frames in, measured frames out, filter and derivative state carried."""

    def __init__(self, params: DaqParams) -> None:
        self.params = params
        self.sample_period_s = 1.0 / params.sample_rate_hz
        self.volts_per_unit = {
            'force': params.adc_range_v / params.force_range_n,
            'stroke': params.adc_range_v / (params.stroke_range_m / 2.0),
            'voltage': params.voltage_gain,
            'sense': params.sense_gain * params.shunt_ohm,
        }
        self._b, self._a = butterworth_lowpass(params.filter_order, params.filter_cutoff_hz, params.sample_rate_hz)
        self._zi_unit = step_steady_state(self._b, self._a)
        self._force_state: FloatArray | None = None
        self._velocity_state = np.zeros(len(self._a) - 1)
        self._last_stroke: float | None = None
        self._rng = np.random.Generator(np.random.PCG64(params.seed))
        self.clipped_total = dict.fromkeys(CHANNELS, 0)

    def filter_response(self, frequency_hz: FloatArray) -> FloatArray:
        """Complex frequency response of the velocity/force low-pass."""
        return frequency_response(self._b, self._a, frequency_hz, self.params.sample_rate_hz)

    def _channel(self, name: str, value: FloatArray, clipped: dict[str, int]) -> FloatArray:
        volts = np.asarray(value, dtype=np.float64) * self.volts_per_unit[name]
        if self.params.noise_v > 0.0:
            volts = volts + self.params.noise_v * self._rng.standard_normal(volts.size)
        sampled, n_clipped = quantise(volts, self.params)
        clipped[name] = n_clipped
        self.clipped_total[name] += n_clipped
        return sampled / self.volts_per_unit[name]

    def condition(self, force: FloatArray, stroke: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The lab's processing of sampled force and stroke: the filtered force and the velocity
        (backward difference of the stroke, then the low-pass), state carried across frames."""
        f_m = np.asarray(force, dtype=np.float64)
        x_m = np.asarray(stroke, dtype=np.float64)
        if not x_m.size:
            return np.zeros(0), np.zeros(0)
        previous = x_m[0] if self._last_stroke is None else self._last_stroke
        raw_velocity = np.diff(np.concatenate([[previous], x_m])) / self.sample_period_s
        self._last_stroke = float(x_m[-1])
        if self._force_state is None:
            self._force_state = self._zi_unit * f_m[0]  # settled on the first reading
        f_filtered, self._force_state = filter_df2t(self._b, self._a, f_m, self._force_state)
        velocity, self._velocity_state = filter_df2t(self._b, self._a, raw_velocity, self._velocity_state)
        return f_filtered, velocity

    def process(
        self, force: FloatArray, displacement: FloatArray, voltage: FloatArray, current: FloatArray
    ) -> MeasuredFrame:
        """Measure one frame of the ideal signals (all sampled at ``sample_rate_hz``)."""
        clipped: dict[str, int] = {}
        f_m = self._channel('force', force, clipped)
        x_m = self._channel('stroke', displacement, clipped)
        v_m = self._channel('voltage', voltage, clipped)
        sense = self._channel('sense', current, clipped) * self.volts_per_unit['sense']
        i_m = sense / self.volts_per_unit['sense']
        f_filtered, velocity = self.condition(f_m, x_m)
        return MeasuredFrame(
            force=f_filtered,
            displacement=x_m,
            velocity=velocity,
            voltage=v_m,
            current=i_m,
            sense_voltage=sense,
            clipped=clipped,
        )
