"""Efficiency definitions (MODEL.md section 5) on analytic signals, and parameter validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_bench.core import (
    DaqParams,
    HysteresisParams,
    LoadParams,
    ParameterError,
    QuarterCarParams,
    RoadParams,
    SineExcitation,
    StepExcitation,
    TransducerParams,
)
from piezo_bench.core.efficiency import MeasuredSignals, measured_figures


def test_measured_figures_of_analytic_sines() -> None:
    """v = V sin, i = I sin: P_ele = VI/2. F x' = F0 X0 w sin cos: net 0, input F0 X0 w / (2 pi)."""
    h = 1e-3
    t = np.arange(0, 10001) * h
    w = 2 * np.pi * 2.0
    f0, x0 = 1000.0, 1e-6
    sig = MeasuredSignals(
        sample_period_s=h,
        force=f0 * np.sin(w * t),
        velocity=x0 * w * np.cos(w * t),
        voltage=10.0 * np.sin(w * t),
        current=2e-4 * np.sin(w * t),
    )
    fig = measured_figures(sig, period_s=0.5)
    assert fig.P_ele_W == pytest.approx(10.0 * 2e-4 / 2, rel=1e-6)
    assert fig.P_mec_net_W == pytest.approx(0.0, abs=1e-9)
    assert fig.P_mec_in_W == pytest.approx(f0 * x0 * w / (2 * np.pi), rel=1e-4)
    assert fig.cycles == 20
    assert fig.E_ele_J == pytest.approx(10.0 * 2e-4 / 2 * 0.5, rel=1e-6)
    assert fig.P_ele_peak_W == pytest.approx(10.0 * 2e-4, rel=1e-4)
    assert fig.eta_P == pytest.approx(fig.E_ele_J / fig.E_mec_in_J)


BAD = [
    (lambda: TransducerParams(mass_kg=-1.0), 'mass_kg', '-1.0'),
    (lambda: TransducerParams(stiffness_n_per_m=math.inf), 'stiffness_n_per_m', 'inf'),
    (lambda: TransducerParams(capacitance_f=math.nan), 'capacitance_f', 'nan'),
    (lambda: LoadParams(resistance_ohm=0.0), 'resistance_ohm', '0.0'),
    (lambda: LoadParams(resistance_ohm=-5.0), 'resistance_ohm', '-5.0'),
    (lambda: RoadParams(road_class='Z'), 'road_class', "'Z'"),
    (lambda: RoadParams(speed_m_per_s=0.0), 'speed_m_per_s', '0.0'),
    (lambda: RoadParams(seed=-3), 'seed', '-3'),
    (lambda: QuarterCarParams(sprung_mass_kg=-450.0), 'sprung_mass_kg', '-450.0'),
    (lambda: HysteresisParams(thresholds_v=(0.1, -0.2), slopes_f=(1e-6, 1e-6)), 'r_2', '-0.2'),
    (lambda: HysteresisParams(thresholds_v=(0.1,), slopes_f=(1e-6, 1e-6)), 'equal length', '1 and 2'),
    (lambda: DaqParams(filter_cutoff_hz=600.0), 'filter_cutoff_hz', '600.0'),
    (lambda: SineExcitation(max_force_n=-1.0), 'max_force_n', '-1.0'),
    (lambda: SineExcitation(max_force_n=500.0, min_force_n=800.0), 'min_force_n', '800.0'),
    (lambda: StepExcitation(force_n=math.nan), 'force_n', 'nan'),
]


@pytest.mark.parametrize(('make', 'name', 'value'), BAD)
def test_bad_parameters_raise_value_errors_that_name_them(make, name: str, value: str) -> None:
    with pytest.raises(ParameterError) as info:
        make()
    assert isinstance(info.value, ValueError)
    assert name in str(info.value)
    assert value in str(info.value)


def test_open_circuit_load_is_allowed() -> None:
    assert LoadParams(resistance_ohm=math.inf).conductance_s == 0.0


def test_table_defaults() -> None:
    stack = TransducerParams()
    assert stack.natural_frequency_hz == pytest.approx(20400, rel=0.01)
    assert stack.coupling_n_per_v**2 / stack.capacitance_f / stack.stiffness_n_per_m == pytest.approx(0.1378, rel=1e-3)
    assert RoadParams(road_class='c').roughness_s0_m3 == 64e-6
    assert RoadParams(road_class='H').roughness_s0_m3 == 65536e-6
