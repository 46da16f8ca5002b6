"""Identification (eq. 17) of parameters the test knows, from runs through the measurement chain."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_bench.core import DaqParams, HysteresisParams, MeasurementChain, SineExcitation, TransducerParams, quantise
from piezo_bench.core.identify import IdentificationError, Measurement, identify, predict
from piezo_bench.core.params import LoadParams

TRUTH = TransducerParams(
    coupling_n_per_v=12.0, hysteresis=HysteresisParams((0.08, 0.25, 0.5), (1.5e-6, 1.0e-6, 2.8e-6))
)
LOAD = LoadParams(51.43e3)


def _measured_run(force_kn: float, f_hz: float, cycles: int, seed: int) -> Measurement:
    """A UTM run of the true stack, seen through the DAQ: ADC steps and noise on every channel."""
    h = 1e-3
    t = np.arange(round(cycles / f_hz / h) + 1) * h
    force = SineExcitation(force_kn * 1e3, f_hz).force(t)
    x, i = predict(TRUTH, Measurement(t, force, np.ones_like(t) * 1e-6, np.ones_like(t), LOAD.resistance_ohm))
    daq = DaqParams(noise_v=0.002, seed=seed)
    chain = MeasurementChain(daq)
    measured = chain.process(force, x, np.zeros_like(t), i)
    rng = np.random.default_rng(seed + 100)
    volts = force * chain.volts_per_unit['force'] + daq.noise_v * rng.standard_normal(t.size)
    raw_force = quantise(volts, daq)[0] / chain.volts_per_unit['force']  # the unfiltered load cell
    return Measurement(t, raw_force, measured.displacement, measured.current, LOAD.resistance_ohm, f'{force_kn} kN')


@pytest.fixture(scope='module')
def fitted():  # type: ignore[no-untyped-def]
    runs = [_measured_run(f, hz, 10, k) for k, (f, hz) in enumerate([(0.5, 1.0), (0.75, 2.0), (1.0, 3.0), (1.25, 5.0)])]
    return identify(runs, fit=('b', 'T', 'r', 'w'), starts=2)


def test_coupling_and_hysteresis_capacitance_are_identified_back(fitted) -> None:  # type: ignore[no-untyped-def]
    assert fitted.params.coupling_n_per_v == pytest.approx(TRUTH.coupling_n_per_v, rel=0.05)
    assert sum(fitted.params.hysteresis.slopes_f) == pytest.approx(sum(TRUTH.hysteresis.slopes_f), rel=0.10)


def test_damping_is_flagged_as_not_identifiable_at_1_to_5_hz(fitted) -> None:  # type: ignore[no-untyped-def]
    """b omega / k ~ 1e-4: the data cannot see b; it must be reported, not fitted to noise."""
    assert 'b' in fitted.undetermined or any('b' in c for c in fitted.combinations)
    assert 'T' not in fitted.undetermined


def test_the_papers_parameter_set_is_not_collinear(fitted) -> None:  # type: ignore[no-untyped-def]
    """b, T, r, w from current and stroke: no combination, a collinearity index well under 20."""
    assert fitted.combinations == ()
    assert fitted.collinearity < 20.0


def test_with_the_current_alone_coupling_and_capacitances_only_combine() -> None:
    """Current alone, C freed: T, C and the hysteresis capacitance are one combination, C is held.

    The quasi-static port shows the current only T / (C + T^2 / k) and the series
    capacitance of C and the operators; the fit must say so and keep C at the datasheet
    value instead of fitting it to noise, and still find T.
    """
    runs = [_measured_run(f, hz, 6, k) for k, (f, hz) in enumerate([(0.5, 1.0), (1.0, 3.0), (1.25, 5.0)])]
    result = identify(runs, fit=('T', 'r', 'w', 'C'), starts=1, use_displacement=False)
    combination = next(c for c in result.combinations if 'C' in c)
    assert 'T' in combination
    assert any(name.startswith('w_') for name in combination)
    assert 'C' in result.undetermined
    assert result.params.capacitance_f == TransducerParams().capacitance_f  # the start value, not a fit
    assert result.params.coupling_n_per_v == pytest.approx(TRUTH.coupling_n_per_v, rel=0.05)
    assert result.collinearity < 20.0  # what is left is separable


def test_the_identified_model_predicts_a_held_out_run(fitted) -> None:  # type: ignore[no-untyped-def]
    held_out = _measured_run(1.5, 2.0, 10, 9)
    _, i_hat = predict(fitted.params, held_out)
    rms = np.sqrt(np.mean((held_out.current_a - i_hat) ** 2)) / np.sqrt(np.mean(held_out.current_a**2))
    assert rms < 0.05


def test_bad_runs_are_refused_with_a_reason() -> None:
    t = np.arange(1000) * 1e-3
    with pytest.raises(IdentificationError, match='current channel is all zero'):
        Measurement(t, np.ones_like(t), np.ones_like(t), np.zeros_like(t), 51430.0)
    with pytest.raises(IdentificationError, match='too few'):
        Measurement(t[:50], np.ones(50), np.ones(50), np.ones(50), 51430.0)
    with pytest.raises(IdentificationError, match='cannot fit z'):
        identify([Measurement(t, np.ones_like(t), np.ones_like(t), np.ones_like(t), 51430.0)], fit=('z',))
