"""The dSpace measurement chain emulation (MODEL.md section 4)."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_bench.core import DaqParams, MeasurementChain, quantise, simpson_integral

DAQ = DaqParams()


def test_adc_step_and_sensor_resolutions() -> None:
    assert DAQ.adc_lsb_v == pytest.approx(20.0 / 65536)
    chain = MeasurementChain(DAQ)
    lsb = DAQ.adc_lsb_v
    assert lsb / chain.volts_per_unit['force'] == pytest.approx(0.763, rel=1e-3)  # N
    assert lsb / chain.volts_per_unit['stroke'] == pytest.approx(0.0305e-6, rel=1e-2)  # the laser's 0.03 um
    assert lsb / chain.volts_per_unit['sense'] == pytest.approx(61.0e-9, rel=1e-2)  # A
    assert chain.volts_per_unit['sense'] == pytest.approx(50 * 100.0)


def test_quantisation_error_is_within_half_a_step_and_on_the_grid() -> None:
    rng = np.random.default_rng(0)
    volts = rng.uniform(-9.9, 9.9, 10000)
    q, clipped = quantise(volts, DAQ)
    assert clipped == 0
    assert np.max(np.abs(q - volts)) <= DAQ.adc_lsb_v / 2 + 1e-15
    np.testing.assert_allclose(q / DAQ.adc_lsb_v, np.round(q / DAQ.adc_lsb_v), atol=1e-9)


def test_saturation_is_counted() -> None:
    q, clipped = quantise(np.array([-12.0, 0.0, 10.5, 9.0]), DAQ)
    assert clipped == 2
    assert q.max() <= 10.0
    assert q.min() >= -10.0


def test_butterworth_magnitude_and_phase_at_cut_off() -> None:
    chain = MeasurementChain(DAQ)
    h = chain.filter_response(np.array([1.0, 100.0]))
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-6)
    assert abs(h[1]) == pytest.approx(1.0 / np.sqrt(2.0), rel=1e-9)  # -3 dB
    assert np.degrees(np.angle(h[1])) == pytest.approx(-135.0, abs=1e-6)  # 3rd order: -3 x 45 deg


@pytest.mark.parametrize('f_hz', [5.0, 100.0, 200.0])
def test_measured_velocity_is_the_filtered_backward_difference(f_hz: float) -> None:
    """A sine stroke: the measured velocity has the gain and phase of diff * Butterworth."""
    fs = DAQ.sample_rate_hz
    t = np.arange(0, 4000) / fs
    amplitude = 100e-6
    chain = MeasurementChain(DAQ)
    zeros = np.zeros_like(t)
    m = chain.process(zeros, amplitude * np.sin(2 * np.pi * f_hz * t), zeros, zeros)
    tail = t > 1.0
    basis = np.column_stack([np.cos(2 * np.pi * f_hz * t[tail]), np.sin(2 * np.pi * f_hz * t[tail])])
    (c, s), *_ = np.linalg.lstsq(basis, m.velocity[tail], rcond=None)
    measured = complex(c, -s) / complex(0.0, -amplitude)
    z = np.exp(1j * 2 * np.pi * f_hz / fs)
    expected = (1 - 1 / z) * fs * chain.filter_response(np.array([f_hz]))[0]
    assert abs(measured / expected - 1.0) < 2e-3


def test_framewise_chain_equals_one_shot() -> None:
    rng = np.random.default_rng(3)
    n = 1000
    signals = [1000 * rng.random(n), 5e-6 * rng.random(n), rng.normal(size=n), 1e-4 * rng.normal(size=n)]
    one = MeasurementChain(DAQ).process(*signals)
    chain = MeasurementChain(DAQ)
    parts = [chain.process(*(s[a:b] for s in signals)) for a, b in [(0, 100), (100, 101), (101, 1000)]]
    for name in ('force', 'displacement', 'velocity', 'voltage', 'current'):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(one, name))


def test_noise_is_seeded_and_adds_the_requested_rms() -> None:
    noisy = DaqParams(noise_v=0.01, seed=5)
    n = 20000
    a = MeasurementChain(noisy).process(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
    b = MeasurementChain(noisy).process(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
    np.testing.assert_array_equal(a.voltage, b.voltage)
    assert np.std(a.voltage) == pytest.approx(0.01, rel=0.05)


def test_simpson_is_exact_for_cubics() -> None:
    t = np.linspace(0.0, 2.0, 201)
    y = 3 * t**3 - t**2 + 2
    assert simpson_integral(y, t[1] - t[0]) == pytest.approx(3 * 4 - 8 / 3 + 4, rel=1e-12)


@pytest.mark.parametrize('n', [2, 3, 4, 5, 10, 11, 1001, 1000])
def test_simpson_matches_scipy_for_odd_and_even_sample_counts(n: int) -> None:
    scipy_integrate = pytest.importorskip('scipy.integrate')
    y = np.random.default_rng(n).normal(size=n)
    assert simpson_integral(y, 0.01) == pytest.approx(float(scipy_integrate.simpson(y, dx=0.01)), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('order', [1, 2, 3, 5, 8])
def test_the_own_butterworth_and_its_loop_are_scipys_to_the_bit(order: int) -> None:
    """The DAQ filter without scipy.signal: the design to rounding, the filtering to the bit
    (the node's frames use the loop, the in-process engine's long arrays the compiled loop)."""
    import scipy.signal

    from piezo_bench.core.iir import butterworth_lowpass, filter_df2t, step_steady_state

    b, a = butterworth_lowpass(order, 100.0, 1000.0)
    b_ref, a_ref = scipy.signal.butter(order, 100.0, btype='low', fs=1000.0)
    np.testing.assert_allclose(b, b_ref, rtol=1e-13)
    np.testing.assert_allclose(a, a_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(step_steady_state(b, a), scipy.signal.lfilter_zi(b, a), rtol=1e-11)
    x = np.random.default_rng(order).normal(size=5000)
    zi = 0.7 * step_steady_state(b, a)
    y_ref, z_ref = scipy.signal.lfilter(b, a, x, zi=zi)
    state = zi
    parts = []
    for start in range(0, x.size, 100):
        y, state = filter_df2t(b, a, x[start : start + 100], state)
        parts.append(y)
    np.testing.assert_array_equal(np.concatenate(parts), y_ref)
    np.testing.assert_array_equal(state, z_ref)
    one_shot, _ = filter_df2t(b, a, x, zi)  # the compiled path
    np.testing.assert_array_equal(one_shot, y_ref)
