"""The PE two-port (MODEL.md section 1-2) against analytic two-port theory."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize

from piezo_bench.core import (
    HysteresisParams,
    LoadParams,
    ProfileExcitation,
    SineExcitation,
    StepSimulator,
    TransducerParams,
    build_force_driven_model,
    simulate_utm,
)
from piezo_bench.core._kernels import play_response, solve_play_voltage

LINEAR = TransducerParams(hysteresis=HysteresisParams.disabled())
H = 1e-3


def _run_force(params: TransducerParams, load: LoadParams, force: np.ndarray, substeps: int = 1):
    sim = StepSimulator(build_force_driven_model(params, load.conductance_s), H, substeps)
    return sim.advance(force[:, None])


def _linear_voltage_per_force(params: TransducerParams, resistance: float, f_hz: float) -> complex:
    """V_p / F of the linear LPEM with a resistor: (m s^2 + b s + k) X = F - T V, (C s + G) V = T s X."""
    s = 2j * math.pi * f_hz
    g = 1.0 / resistance
    mech = params.mass_kg * s**2 + params.damping_n_s_per_m * s + params.stiffness_n_per_m
    return params.coupling_n_per_v * s / (mech * (params.capacitance_f * s + g) + params.coupling_n_per_v**2 * s)


def _fit_sine(signal: np.ndarray, t: np.ndarray, f_hz: float) -> complex:
    basis = np.column_stack([np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t), np.ones_like(t)])
    (c, s, _), *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return complex(c, -s)


@pytest.mark.parametrize('hysteresis', [HysteresisParams(), HysteresisParams.disabled()])
def test_open_circuit_stiffness_is_k_plus_t2_over_c(hysteresis: HysteresisParams) -> None:
    params = TransducerParams(hysteresis=hysteresis)
    force = np.linspace(0.0, 1000.0, 2001)  # slow ramp, 2 s
    frame = _run_force(params, LoadParams(resistance_ohm=math.inf), force)
    x = frame.output('displacement')
    xd = frame.output('velocity')
    # quasi-static: F = (k + T^2/C) x + b x'  (the ramp's rate loads the damper by ~3e-6 of F)
    elastic = force[1000:] - params.damping_n_s_per_m * xd[1000:]
    np.testing.assert_allclose(elastic / x[1000:], params.open_circuit_stiffness_n_per_m, rtol=1e-8)


def test_short_circuit_charge_is_t_times_x() -> None:
    force = np.linspace(0.0, 1000.0, 2001)
    frame = _run_force(LINEAR, LoadParams(resistance_ohm=1.0), force)
    x = frame.output('displacement')
    q = frame.terminal_charge
    np.testing.assert_allclose(q[500:], LINEAR.coupling_n_per_v * x[500:], rtol=1e-4)
    # shorted leads: the stack is as stiff as k alone
    np.testing.assert_allclose(force[500:] / x[500:], LINEAR.stiffness_n_per_m, rtol=1e-4)


def test_short_circuit_with_hysteresis_obeys_the_node_equation() -> None:
    """Shorted: v_t = v_h, so q_p = T x - C v_h (eq. 4-6), and v_h sits on the PI branch."""
    params = TransducerParams()
    force = np.linspace(0.0, 1000.0, 2001)
    frame = _run_force(params, LoadParams(resistance_ohm=1.0), force)
    x = frame.output('displacement')
    vh = frame.hysteresis_voltage
    expected = params.coupling_n_per_v * x - params.capacitance_f * vh
    np.testing.assert_allclose(frame.terminal_charge[500:], expected[500:], rtol=1e-4)
    assert vh[-1] > max(params.hysteresis.thresholds_v)  # all operators have yielded


def test_linear_port_matches_two_port_transfer_function() -> None:
    f_hz, resistance = 2.0, 51.43e3
    t = np.arange(0, 6001) * H
    force = 500.0 * np.sin(2 * np.pi * f_hz * t)
    frame = _run_force(LINEAR, LoadParams(resistance_ohm=resistance), force)
    tail = t > 3.0
    measured = _fit_sine(frame.output('voltage')[tail], t[tail], f_hz) / complex(0, -500.0)
    expected = _linear_voltage_per_force(LINEAR, resistance, f_hz)
    assert abs(measured / expected - 1.0) < 1e-4


def test_hysteresis_tends_to_the_linear_port_as_its_capacitance_grows() -> None:
    big = TransducerParams(hysteresis=HysteresisParams(thresholds_v=(1e-6,), slopes_f=(1.0,)))
    exc = SineExcitation(max_force_n=1000.0, frequency_hz=2.0)
    p_lin = simulate_utm(exc, 5.0, transducer=LINEAR).report.ideal.P_ele_W
    p_big = simulate_utm(exc, 5.0, transducer=big).report.ideal.P_ele_W
    assert p_big == pytest.approx(p_lin, rel=1e-4)


@pytest.mark.parametrize('scale', [3, 10])
def test_play_operators_are_rate_independent(scale: int) -> None:
    """The same input path at another speed gives the same (v, q) points."""
    r = np.array([0.094, 0.213, 0.584])
    w = np.array([1.2e-6, 0.8e-6, 2.3e-6])
    phase = np.linspace(0.0, 6 * np.pi, 3001)
    v_ref = 1.5 * np.sin(phase) * np.exp(-phase / 20)
    q_ref = np.empty_like(v_ref)
    play_response(v_ref, np.zeros(3), r, w, q_ref)
    # the same path traversed `scale` times slower: points inserted on its straight segments
    idx = np.linspace(0, 3000, 3000 * scale + 1)
    v_slow = np.interp(idx, np.arange(3001), v_ref)
    q_slow = np.empty_like(v_slow)
    play_response(v_slow, np.zeros(3), r, w, q_slow)
    np.testing.assert_allclose(q_slow[::scale], q_ref, rtol=1e-12, atol=1e-18)


def test_play_loop_area_is_the_analytic_dissipation_and_positive() -> None:
    """Each operator's loop encloses 4 r_j w_j (A - r_j) for an amplitude A > r_j."""
    r = np.array([0.094, 0.213, 0.584])
    w = np.array([1.2e-6, 0.8e-6, 2.3e-6])
    amplitude = 1.0
    v = amplitude * np.sin(np.linspace(0.0, 4 * np.pi, 40001))
    q = np.empty_like(v)
    dissipated = play_response(v, np.zeros(3), r, w, q)
    half = v.size // 2
    loop = np.sum(0.5 * (v[half + 1 :] + v[half:-1]) * np.diff(q[half:]))  # closed second period
    expected = np.sum(4.0 * r * w * (amplitude - r))
    assert loop > 0.0
    assert loop == pytest.approx(expected, rel=1e-3)
    assert dissipated > loop  # the first period's virgin branch dissipates too


def test_random_closed_loops_are_passive() -> None:
    """Out-and-back paths: int v dq = stored sum_j w_j p_j^2 / 2 + dissipated, both >= 0."""
    rng = np.random.default_rng(0)
    r = np.array([0.094, 0.213, 0.584])
    w = np.array([1.2e-6, 0.8e-6, 2.3e-6])
    for _ in range(50):
        path = np.cumsum(rng.normal(0.0, 0.2, 400))
        v = np.concatenate([[0.0], path, path[::-1], [0.0]])
        v = np.interp(np.linspace(0, v.size - 1, 50 * v.size), np.arange(v.size), v)
        q = np.empty_like(v)
        p = np.zeros(3)
        dissipated = play_response(v, p, r, w, q)
        work = np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(q))
        stored = 0.5 * np.sum(w * p**2)
        assert work > 0.0
        # trapezoidal int v dq is off where an operator yields mid-interval: 1e-3 at this density
        assert work == pytest.approx(stored + dissipated, rel=1e-3)


def test_inverse_solve_recovers_the_forward_map() -> None:
    rng = np.random.default_rng(1)
    r = np.array([0.094, 0.213, 0.584])
    w = np.array([1.2e-6, 0.8e-6, 2.3e-6])
    p = np.zeros(3)
    v_prev = 0.0
    for v_true in rng.normal(0.0, 0.8, 200):
        q_out = np.empty(1)
        p_trial = p.copy()
        play_response(np.array([v_true]), p_trial, r, w, q_out)
        slope = -1e-6  # a conductance-like leak: Q(v) = offset + slope v has one root
        v = solve_play_voltage(p, r, w, slope, q_out[0] - slope * v_true, v_prev)
        assert v == pytest.approx(v_true, abs=1e-9)
        p = p_trial
        v_prev = v


def test_power_maximum_over_load_where_two_port_theory_puts_it() -> None:
    """Linear port, sine force: simulated P_ele(R) follows the two-port curve, peak at 1/(w C_free)."""
    f_hz = 2.0
    omega = 2 * np.pi * f_hz
    t = np.arange(0, 5001) * H
    force = 500.0 * np.sin(omega * t)
    resistances = np.geomspace(5e3, 100e3, 13)
    simulated = []
    for resistance in resistances:
        frame = _run_force(LINEAR, LoadParams(resistance_ohm=resistance), force)
        tail = t >= 3.0
        simulated.append(np.sum(frame.energy[tail, 1]) / (t[tail][-1] - t[tail][0] + H))
    simulated = np.array(simulated)
    theory = np.array([abs(_linear_voltage_per_force(LINEAR, rr, f_hz) * 500.0) ** 2 / (2 * rr) for rr in resistances])
    np.testing.assert_allclose(simulated, theory, rtol=2e-3)
    # maximum of the simulated curve: parabola in log R through the three best points
    k = int(np.argmax(simulated))
    x = np.log(resistances[k - 1 : k + 2])
    a, b, _ = np.polyfit(x, simulated[k - 1 : k + 2], 2)
    r_peak = math.exp(-b / (2 * a))
    r_theory = 1.0 / (omega * LINEAR.free_capacitance_f)
    exact = scipy.optimize.minimize_scalar(
        lambda lr: -(abs(_linear_voltage_per_force(LINEAR, math.exp(lr), f_hz)) ** 2) / math.exp(lr),
        bounds=(math.log(5e3), math.log(1e5)),
        method='bounded',
    )
    assert math.exp(exact.x) == pytest.approx(r_theory, rel=1e-3)
    assert r_peak == pytest.approx(r_theory, rel=0.03)


@pytest.mark.parametrize(
    'excitation',
    [SineExcitation(max_force_n=1000.0, frequency_hz=2.0), SineExcitation(max_force_n=1500.0, frequency_hz=5.0)],
)
def test_energy_balance_closes_on_a_utm_sine(excitation: SineExcitation) -> None:
    report = simulate_utm(excitation, 20.0).report
    assert report.energy_balance.relative_residual < 5e-3
    assert report.energy_balance.hysteresis_J > 0.0
    assert report.energy_balance.electrical_J > 0.0


def test_halving_the_step_changes_p_ele_by_less_than_half_a_percent() -> None:
    exc = SineExcitation(max_force_n=1000.0, frequency_hz=3.0)
    p1 = simulate_utm(exc, 10.0, substeps=1).report.ideal.P_ele_W
    p2 = simulate_utm(exc, 10.0, substeps=2).report.ideal.P_ele_W
    p4 = simulate_utm(exc, 10.0, substeps=4).report.ideal.P_ele_W
    assert abs(p2 / p1 - 1.0) < 5e-3
    assert abs(p4 / p1 - 1.0) < 5e-3


def test_frames_of_any_length_give_the_one_shot_samples() -> None:
    force = SineExcitation(1000.0, 4.0).force(np.arange(0, 1000) * H)
    model = build_force_driven_model(TransducerParams(), LoadParams().conductance_s)
    one = StepSimulator(model, H).advance(force[:, None])
    sim = StepSimulator(model, H)
    parts = [sim.advance(force[a:b, None]) for a, b in [(0, 1), (1, 100), (100, 357), (357, 1000)]]
    np.testing.assert_array_equal(np.concatenate([p.states for p in parts]), one.states)
    np.testing.assert_array_equal(np.concatenate([p.energy for p in parts]), one.energy)


def test_profile_excitation_replays_a_recorded_force() -> None:
    t = np.arange(0, 2001) * H
    force = SineExcitation(1000.0, 2.0).force(t)
    recorded = ProfileExcitation(tuple(t), tuple(force), period_s=0.5)
    a = simulate_utm(SineExcitation(1000.0, 2.0), 2.0).report.ideal
    b = simulate_utm(recorded, 2.0).report.ideal
    assert b.P_ele_W == pytest.approx(a.P_ele_W, rel=1e-12)
    assert b.eta_P == pytest.approx(a.eta_P, rel=1e-12)


def test_expm_of_multiples_is_expm_of_each_multiple_to_the_bit() -> None:
    """The circuits' tables balance a matrix once for all its multiples: not a bit changes."""
    from piezo_bench.core.circuits import build_circuit_model
    from piezo_bench.core.linear import expm, expm_of_multiples
    from piezo_bench.core.params import CircuitParams

    stack = build_force_driven_model(TransducerParams(), 1 / 51430)
    ring = build_circuit_model(build_force_driven_model(TransducerParams(), 0.0), CircuitParams('sshi_parallel'))
    scales = [H / 2**level for level in range(20)]
    for aug in (stack.system.augmented(), *(system.augmented() for system in ring.systems)):
        for got, scale in zip(expm_of_multiples(aug, scales), scales, strict=True):
            assert np.array_equal(got, expm(aug * scale))


def test_expm_matches_the_closed_form_and_scipy_on_the_stiff_stack() -> None:
    """The core's own matrix exponential: a lightly damped 20 kHz oscillator over a 1 ms step
    (the stack's mode, badly scaled: k / m ~ 1.6e10 beside 1) in closed form, and the exact
    FOH block of the force-driven stack against scipy."""
    import scipy.linalg

    from piezo_bench.core.linear import expm

    m, k, b = LINEAR.mass_kg, LINEAR.stiffness_n_per_m, 1e-3
    omega = math.sqrt(k / m)
    a = np.array([[0.0, 1.0], [-k / m, -b / m]])
    zeta_omega = b / (2 * m)
    wd = math.sqrt(omega**2 - zeta_omega**2)
    decay = math.exp(-zeta_omega * H)
    c, s = math.cos(wd * H), math.sin(wd * H)
    exact = decay * np.array(
        [
            [c + zeta_omega / wd * s, s / wd],
            [-(omega**2) / wd * s, c - zeta_omega / wd * s],
        ]
    )
    scale = np.diag([1.0, 1.0 / omega])  # compare in units where both states are O(1)
    in_scale = np.linalg.inv(scale) @ expm(a * H) @ scale
    np.testing.assert_allclose(in_scale, np.linalg.inv(scale) @ exact @ scale, atol=1e-9)

    model = build_force_driven_model(TransducerParams(), 1 / 51430)
    aug = model.system.augmented()
    n = aug.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = aug
    block[:n, n:] = np.eye(n)
    reference = scipy.linalg.expm(block * H)
    assert np.max(np.abs(expm(block * H) - reference)) < 1e-12 * np.max(np.abs(reference))
    rng = np.random.default_rng(4)
    for _ in range(5):
        random = rng.normal(size=(6, 6)) * 10 ** rng.uniform(-3, 1)
        np.testing.assert_allclose(expm(random), scipy.linalg.expm(random), rtol=1e-10, atol=1e-12)
