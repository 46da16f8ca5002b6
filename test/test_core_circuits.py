"""The interface circuits of MODEL.md section 8: closed forms, energy, events, sensor, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from piezo_bench.core import (
    HysteresisParams,
    ProfileRoad,
    QuarterCarParams,
    RoadGenerator,
    RoadParams,
    SineExcitation,
    TransducerParams,
    build_force_driven_model,
    build_road_model,
    simulate_road,
    simulate_road_split,
    simulate_utm,
)
from piezo_bench.core.circuits import CircuitSimulator, build_circuit_model, inversion_resistance_ohm
from piezo_bench.core.harvester import port_current, port_current_scale
from piezo_bench.core.params import CIRCUITS, CircuitParams, ParameterError

LINEAR = TransducerParams(hysteresis=HysteresisParams.disabled())
C_F = LINEAR.capacitance_f + LINEAR.coupling_n_per_v**2 / LINEAR.stiffness_n_per_m
ALPHA_F = LINEAR.coupling_n_per_v / LINEAR.stiffness_n_per_m
H = 1e-3
INTERFACE = tuple(c for c in CIRCUITS if c != 'resistive')


def test_table_5_gives_the_closed_forms_constants() -> None:
    """MODEL.md section 8: alpha_F = 4.121e-8 C/N, C_F = 3.641 uF; Q_a = 1.854e-5 C at 1 kN."""
    assert pytest.approx(4.121e-8, rel=1e-3) == ALPHA_F
    assert pytest.approx(3.641e-6, rel=1e-3) == C_F
    sine = SineExcitation(1000.0, 2.0)
    assert ALPHA_F * 0.5 * (sine.max_force_n - sine.min_force_n) == pytest.approx(1.854e-5, rel=1e-3)


def _steady_dc_power(circuit: CircuitParams, force_kn: float, f_hz: float, cycles: int = 16) -> float:
    """Power into the held battery over the last half of the cycles, hysteresis off [W]."""
    sine = SineExcitation(force_kn * 1e3, f_hz)
    n = round(cycles / f_hz / H)
    force = sine.force(np.arange(n + 1) * H)[:, None]
    sim = CircuitSimulator(build_circuit_model(build_force_driven_model(LINEAR, 0.0), circuit), H)
    frame = sim.advance(force)
    half = n // 2
    return float(frame.energy[half + 1 :, 3].sum()) / ((n - half) * H)


def _q_a(force_kn: float) -> float:
    sine = SineExcitation(force_kn * 1e3, 1.0)
    return ALPHA_F * 0.5 * (sine.max_force_n - sine.min_force_n)


def _closed_form(name: str, v_s: float, force_kn: float, f: float, gamma: float, v_d: float, eta: float) -> float:
    q_a = _q_a(force_kn)
    if name == 'bridge':
        return 4 * f * v_s * (q_a - C_F * (v_s + 2 * v_d))
    if name == 'sshi_parallel':
        return 2 * f * v_s * (2 * q_a - C_F * (1 - gamma) * v_s)
    if name == 'sshi_series':
        return 4 * f * (1 + gamma) / (1 - gamma) * v_s * (q_a - C_F * v_s)
    return 4 * eta * f * q_a**2 / C_F


@pytest.mark.parametrize(
    ('name', 'force_kn', 'f_hz', 'v_fraction', 'gamma', 'v_d', 'eta'),
    [
        ('bridge', 1.0, 2.0, 1.0, 0.75, 0.0, 0.8),
        ('bridge', 1.5, 1.0, 0.6, 0.75, 0.0, 0.8),
        ('bridge', 1.0, 2.0, 0.8, 0.75, 0.2, 0.8),  # a diode drop
        ('bridge', 0.5, 5.0, 0.5, 0.75, 0.3, 0.8),
        ('sshi_parallel', 1.0, 2.0, 1.0, 0.75, 0.0, 0.8),
        ('sshi_parallel', 1.25, 3.0, 0.5, 0.6, 0.0, 0.8),
        ('sshi_series', 1.0, 2.0, 1.0, 0.75, 0.0, 0.8),
        ('sshi_series', 0.75, 1.0, 0.7, 0.7, 0.0, 0.8),  # R_inv's formula is exact as gamma -> 1: 0.5 is 2.5 % off
        ('sece', 1.0, 2.0, 1.0, 0.75, 0.0, 1.0),
        ('sece', 1.5, 4.0, 1.0, 0.75, 0.0, 0.7),
    ],
)
def test_each_circuit_meets_its_closed_form_at_steady_state(
    name: str, force_kn: float, f_hz: float, v_fraction: float, gamma: float, v_d: float, eta: float
) -> None:
    """Quasi-static UTM sine, hysteresis off, battery held: within 2 % of MODEL.md section 8."""
    q_a = _q_a(force_kn)
    optimum = {'bridge': q_a / (2 * C_F), 'sshi_parallel': q_a / (C_F * (1 - gamma)), 'sshi_series': q_a / (2 * C_F)}
    v_s = v_fraction * optimum.get(name, 5.0)
    circuit = CircuitParams(
        circuit=name,
        dc_load='battery',
        battery_v=v_s,
        diode_drop_v=v_d,
        gamma=gamma,
        conversion_efficiency=eta,
        diode_resistance_ohm=0.1,
    )
    expected = _closed_form(name, v_s, force_kn, f_hz, gamma, v_d, eta)
    assert _steady_dc_power(circuit, force_kn, f_hz) == pytest.approx(expected, rel=0.02)


def test_the_paper_figures_of_model_md_at_1_kn_2_hz() -> None:
    """Bridge P* = 0.189 mW at 2.55 V, parallel SSHI 1.51 mW at 20.4 V, SECE (eta_c 1) 0.756 mW."""
    cases = [
        (CircuitParams(circuit='bridge', dc_load='battery', battery_v=2.55, diode_drop_v=0.0), 0.189e-3),
        (CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=20.4, diode_drop_v=0.0), 1.51e-3),
        (CircuitParams(circuit='sece', dc_load='battery', battery_v=5.0, conversion_efficiency=1.0), 0.756e-3),
    ]
    for circuit, paper in cases:
        assert _steady_dc_power(circuit, 1.0, 2.0) == pytest.approx(paper, rel=0.02), circuit.circuit


def test_the_ring_inverts_by_gamma() -> None:
    """R_inv = -(2/pi) ln(gamma) sqrt(L/C_F): one ring of the parallel SSHI takes v_p to about -gamma v_p."""
    assert inversion_resistance_ohm(0.75, 47e-3, 3.641e-6) == pytest.approx(20.9, rel=0.01)
    circuit = CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=100.0, diode_drop_v=0.0)
    sine = SineExcitation(1000.0, 2.0)
    force = sine.force(np.arange(2001) * H)[:, None]
    frame = CircuitSimulator(build_circuit_model(build_force_driven_model(LINEAR, 0.0), circuit), H).advance(force)
    v = frame.output('voltage')
    ring = int(np.flatnonzero(frame.modes >= 3)[0])  # the first switching instant's interval
    before, after = v[ring - 1], v[ring + 2]
    assert -after / before == pytest.approx(0.75, abs=0.03)


@pytest.mark.parametrize('name', INTERFACE)
def test_energy_balances_close_with_hysteresis_on_the_utm(name: str) -> None:
    circuit = CircuitParams(circuit=name, dc_load='resistor')
    result = simulate_utm(SineExcitation(1000.0, 2.0), 5.0, circuit=circuit)
    assert result.report.energy_balance.relative_residual < 1e-4
    assert result.circuit is not None
    assert result.circuit['energy_balance']['relative_residual'] < 1e-9  # type: ignore[index]


@pytest.mark.parametrize('name', INTERFACE)
def test_energy_balances_close_with_hysteresis_on_a_road(name: str) -> None:
    circuit = CircuitParams(circuit=name, dc_load='battery', battery_v=3.0)
    result = simulate_road(duration_s=20.0, circuit=circuit)
    assert result.report.energy_balance.relative_residual < 1e-4
    assert result.circuit is not None
    assert result.circuit['energy_balance']['relative_residual'] < 1e-9  # type: ignore[index]


@pytest.mark.parametrize('name', INTERFACE)
def test_the_element_as_a_capacitor_gives_the_powers_of_the_element_solved_in_fine_blocks(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where its current keeps one sign, the hysteresis element is the exact capacitor of its
    operators at their edges, ``v_h`` a state (ELEMENT_MODES); solved block by block there too
    (RING_BLOCKS a ring period, H / 2^COND_LEVEL while the bridge conducts), it gives the same
    powers, to 6e-5 on this sine; the exact one's stack balance closes to rounding (1e-10)."""
    from piezo_bench.core import circuits

    circuit = CircuitParams(circuit=name, dc_load='resistor')

    def run() -> tuple[float, float, float]:
        result = simulate_utm(SineExcitation(1000.0, 2.0), 5.0, circuit=circuit)
        assert result.circuit is not None
        storage, dc = result.circuit['P_into_storage_W'], result.circuit['P_dc_load_W']
        return float(storage), float(dc), result.report.energy_balance.relative_residual  # type: ignore[arg-type]

    exact = run()
    monkeypatch.setitem(circuits.ELEMENT_MODES, name, ())
    solved = run()
    np.testing.assert_allclose(exact[:2], solved[:2], rtol=2e-4)
    assert exact[2] < 1e-8


def test_a_ring_whose_drive_the_dead_band_takes_does_not_start() -> None:
    """A switching instant at which ``v_p`` is smaller than the way ``v_h`` has to go through the
    element's dead band before any charge moves: the element blocks, ``v_p`` goes to 0 with no
    current, and no ring starts. On a 4 N swing (``v_p`` within 0.05 V, the narrowest band
    2 x 0.094 V) SECE harvests nothing with hysteresis, and without it does. The series SSHI's
    ring is driven by what ``v_p`` has beyond the bridge's clamp (0.4 V on an empty storage): on
    a 40 N swing (``v_p`` to 0.45 V) it too rings only without hysteresis."""
    weak = SineExcitation(104.0, 2.0, 100.0)
    with_band = simulate_utm(weak, 2.0, circuit=CircuitParams('sece'))
    assert with_band.circuit is not None
    assert with_band.circuit['P_into_storage_W'] == 0.0
    assert not np.any(with_band.signals['inductor_current'])
    assert np.max(np.abs(with_band.signals['voltage'])) < 0.06
    linear = simulate_utm(weak, 2.0, transducer=LINEAR, circuit=CircuitParams('sece'))
    assert linear.circuit is not None
    assert linear.circuit['P_into_storage_W'] > 0.0  # type: ignore[operator]
    beyond_clamp = SineExcitation(140.0, 2.0, 100.0)
    series = simulate_utm(beyond_clamp, 2.0, circuit=CircuitParams('sshi_series'))
    assert series.circuit is not None
    assert series.circuit['P_switch_W'] == 0.0
    assert series.circuit['P_into_storage_W'] == 0.0
    assert 0.44 < np.max(np.abs(series.signals['voltage'])) < 0.46
    series_linear = simulate_utm(beyond_clamp, 2.0, transducer=LINEAR, circuit=CircuitParams('sshi_series'))
    assert series_linear.circuit is not None
    assert series_linear.circuit['P_switch_W'] > 0.0  # type: ignore[operator]


@pytest.mark.parametrize(
    ('road', 'circuit'),
    [
        # small swings: the parallel ring holds the element's operators at their kinks
        (
            RoadParams(road_class='A', speed_m_per_s=5.0 / 3.6),
            CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=1.0),
        ),
        # the road moves v_p past the clamp during a ring; the bridge closes on it at its end
        (
            RoadParams(road_class='E', speed_m_per_s=100.0 / 3.6),
            CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=1.0),
        ),
        (
            RoadParams(road_class='E', speed_m_per_s=100.0 / 3.6),
            CircuitParams(circuit='bridge', dc_load='battery', battery_v=1.0),
        ),
        # 45 sensor wakes a second, each dropping V_s under the conducting bridge
        (RoadParams(road_class='E'), CircuitParams(circuit='sshi_parallel', dc_load='sensor')),
    ],
)
def test_energy_balances_close_on_the_roads_that_strain_them(road: RoadParams, circuit: CircuitParams) -> None:
    result = simulate_road(road, duration_s=20.0, circuit=circuit)
    assert result.report.energy_balance.relative_residual < 1e-4


def test_the_bridge_conducts_beside_a_parallel_ring_past_its_clamp() -> None:
    """MODEL.md 8: the bridge conducts while ``abs(v_p) >= V_s + 2 V_D``, during a ring too.

    Road E at 100 km/h moves ``v_p`` past the clamp within a ring's 1.3 ms; the ring then goes on
    with the bridge conducting beside it (modes 5-8), ``v_p`` held at the clamp, and ends into the
    bridge still conducting. Every sample of a ring alone is within the clamp, every sample of a
    ring with the bridge at it, the diodes only take energy, and the harvester's port law gives
    the model's current in both.
    """
    circuit = CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=1.0)
    result = simulate_road(RoadParams(road_class='E', speed_m_per_s=100 / 3.6), duration_s=5.0, circuit=circuit)
    s = result.signals
    mode, v = s['circuit_mode'].astype(np.int64), s['voltage']
    clamp = circuit.battery_v + 2.0 * circuit.diode_drop_v
    beside = np.isin(mode, (5, 6, 7, 8))
    assert np.count_nonzero(beside) > 20
    alone = np.isin(mode, (3, 4))
    assert np.all(np.abs(v[alone]) <= clamp + 1e-6)
    positive = np.isin(mode, (5, 7))
    assert np.all(v[positive] >= clamp - 1e-6)
    assert np.all(v[beside & ~positive] <= -clamp + 1e-6)
    law = port_current(circuit, s['circuit_mode'], v, s['storage_voltage'], s['inductor_current'])
    scale = port_current_scale(circuit, s['circuit_mode'], v, s['storage_voltage'], s['inductor_current'])
    assert np.max(np.abs(law - s['current'])) <= 1e-9 * scale
    assert np.min(s['step_diodes_J']) > -1e-12  # no diode gives energy back (not even past the event count)
    assert result.report.energy_balance.relative_residual < 1e-4
    assert result.circuit is not None
    assert result.circuit['energy_balance']['relative_residual'] < 1e-9  # type: ignore[index]


def test_the_sensor_nodes_wakes_and_quiescent_draw_are_the_energy_it_took() -> None:
    circuit = CircuitParams(circuit='sshi_series', dc_load='sensor')
    result = simulate_utm(SineExcitation(1000.0, 2.0), 20.0, circuit=circuit)
    summary = result.circuit
    assert summary is not None
    wakes = summary['sensor_wakes']
    assert isinstance(wakes, int)
    assert wakes > 10
    drawn = summary['energy_balance']['dc_load_J']  # type: ignore[index]
    v_s = result.signals['storage_voltage']
    # an empty C_s at the start: the node runs from its first wake on (and V_s stays up then)
    first = int(np.flatnonzero(result.signals['sensor_wakes'])[0])
    assert float(np.min(v_s[first:])) > 1.0
    quiescent = circuit.sensor_quiescent_a * float(np.sum(0.5 * (v_s[first + 1 :] + v_s[first:-1]))) * H
    assert drawn == pytest.approx(wakes * circuit.sensor_burst_j + quiescent, rel=1e-3)
    assert float(np.max(v_s)) <= circuit.sensor_on_v + 1e-6  # it wakes the instant V_s reaches V_on


@pytest.mark.parametrize('name', INTERFACE)
def test_the_sensor_node_browns_out_on_an_empty_storage_instead_of_drawing_it_negative(name: str) -> None:
    """A quiescent current cannot flow out of an empty capacitor: at V_s = 0 the node stops
    drawing, until it wakes again at V_on."""
    # no force on the stack: the node lives on its charge, C_s V_0 / I_q = 0.5 s, and takes all of it
    v0 = 0.01
    params = CircuitParams(circuit=name, dc_load='sensor', initial_storage_v=v0)
    frame = CircuitSimulator(build_circuit_model(build_force_driven_model(LINEAR, 0.0), params), H).advance(
        np.zeros((1000, 1))
    )
    v_s = frame.storage_voltage
    t_empty = params.storage_f * v0 / params.sensor_quiescent_a
    drained = np.arange(v_s.size) * H
    np.testing.assert_allclose(
        v_s[drained < t_empty],
        v0 - params.sensor_quiescent_a * drained[drained < t_empty] / params.storage_f,
        atol=1e-12,
    )
    assert float(np.min(v_s)) > -1e-9
    assert float(np.ptp(v_s[drained > t_empty + H])) < 1e-15  # empty, and no more drawn
    assert float(np.sum(frame.energy[:, 3])) == pytest.approx(0.5 * params.storage_f * v0**2, rel=1e-6)
    # road A at walking pace harvests less than the node draws: from empty it never runs
    road = RoadParams(road_class='A', speed_m_per_s=5.0 / 3.6)
    empty = simulate_road(road=road, duration_s=10.0, circuit=CircuitParams(circuit=name, dc_load='sensor'))
    assert empty.circuit is not None
    assert empty.circuit['P_dc_load_W'] == 0.0
    assert float(np.min(empty.signals['storage_voltage'])) >= 0.0


def test_halving_the_step_changes_no_circuits_power_by_half_a_percent() -> None:
    """Events are located inside the step: a 60 s class C road at 1 kHz and at 2 kHz agree."""
    for name in INTERFACE:
        circuit = CircuitParams(circuit=name, dc_load='battery', battery_v=3.0)
        coarse = simulate_road(duration_s=60.0, circuit=circuit)
        fine = simulate_road(duration_s=60.0, circuit=circuit, substeps=2)
        p_coarse, p_fine = coarse.circuit['P_dc_load_W'], fine.circuit['P_dc_load_W']  # type: ignore[index]
        assert p_coarse == pytest.approx(p_fine, rel=5e-3), name


def test_power_against_load_is_smooth_with_hysteresis_on() -> None:
    """No chatter from switching: the bridge's power over battery voltage has one maximum."""
    volts = np.linspace(0.5, 6.0, 12)
    powers = [
        simulate_utm(
            SineExcitation(1000.0, 2.0), 3.0, circuit=CircuitParams(circuit='bridge', dc_load='battery', battery_v=v)
        ).circuit['P_dc_load_W']  # type: ignore[index]
        for v in volts
    ]
    steps = np.sign(np.diff(powers))
    assert np.count_nonzero(np.diff(steps)) == 1  # rises, then falls


def test_the_split_engine_steps_the_circuit_as_the_in_process_road_does() -> None:
    circuit = CircuitParams(circuit='sshi_parallel', dc_load='resistor')
    tight = simulate_road(duration_s=10.0, circuit=circuit).circuit
    split = simulate_road_split(duration_s=10.0, circuit=circuit).circuit
    assert tight is not None
    assert split is not None
    assert split['P_dc_load_W'] == pytest.approx(tight['P_dc_load_W'], rel=0.01)


@pytest.mark.parametrize('circuit', INTERFACE)
def test_the_split_engine_agrees_with_the_tight_one_for_every_circuit(circuit: str) -> None:
    """The node bench's coupling (the split engine) within 0.2 % of the tight engine, on a road and on a
    smooth sine: a ring moves the stack's stroke within a millisecond, and through the strut's damper
    (``F = F_b - k2 x - b2 x'``, closed in the stack's step) the switching detector sees it at once."""
    t = np.arange(0, 8001) * H
    sine = ProfileRoad(t, 0.005 * np.sin(2 * np.pi * 2.0 * t))  # a 2 Hz swell of 5 mm
    # a detector hysteresis of 2 N: on a smooth swell the tight engine's detector also answers the ring's
    # own ~0.2 N kick of the unsprung mass with another ring (see README), which a frame's lag cannot see
    cases = [(RoadParams(), CircuitParams(circuit=circuit)), (sine, CircuitParams(circuit=circuit, min_swing_n=2.0))]
    for road, params in cases:
        tight = simulate_road(road, duration_s=8.0, circuit=params)
        split = simulate_road_split(road, duration_s=8.0, circuit=params)
        assert tight.circuit is not None
        assert split.circuit is not None
        for name in ('P_into_storage_W', 'P_dc_load_W'):
            assert split.circuit[name] == pytest.approx(tight.circuit[name], rel=2e-3), (road, name)
        assert split.report.ideal.P_mec_in_W == pytest.approx(tight.report.ideal.P_mec_in_W, rel=2e-3)


def test_frames_of_any_length_give_the_same_samples() -> None:
    circuit = CircuitParams(circuit='bridge', dc_load='sensor')
    model = build_circuit_model(build_road_model(QuarterCarParams(), TransducerParams(), 0.0), circuit)
    heights = RoadGenerator(RoadParams()).generate(3001).height[:, None]
    whole = CircuitSimulator(model, H).advance(heights)
    sim = CircuitSimulator(model, H)
    parts = [sim.advance(heights[a : a + 77]) for a in range(0, 3001, 77)]
    assert np.array_equal(np.concatenate([p.states for p in parts]), whole.states)
    assert np.array_equal(np.concatenate([p.energy for p in parts]), whole.energy)


@pytest.mark.parametrize(
    ('kwargs', 'words'),
    [
        ({'circuit': 'sshi_parallel', 'gamma': 1.0}, 'gamma (inversion factor) must be in [0, 1)'),
        ({'circuit': 'sshi_parallel', 'gamma': -0.1}, 'gamma'),
        ({'circuit': 'bridge', 'diode_drop_v': -0.1}, 'diode_drop_v must be >= 0'),
        ({'circuit': 'bridge', 'storage_f': 0.0}, 'storage_f must be > 0'),
        ({'circuit': 'bridge', 'battery_v': 3.0}, 'not a battery'),
        ({'circuit': 'bridge', 'dc_load': 'battery'}, 'needs battery_v > 0'),
        ({'circuit': 'flux_capacitor'}, "unknown circuit 'flux_capacitor'"),
        ({'circuit': 'sece', 'conversion_efficiency': 1.5}, 'conversion_efficiency'),
        ({'circuit': 'bridge', 'dc_load': 'sensor', 'sensor_burst_j': 1.0}, 'could never wake'),
        ({'circuit': 'sshi_series', 'gamma': 0.0}, 'has no series SSHI ring'),
    ],
)
def test_bad_circuit_parameters_are_named(kwargs: dict[str, object], words: str) -> None:
    with pytest.raises(ParameterError, match=r'.*') as info:
        CircuitParams(**kwargs)  # type: ignore[arg-type]
    assert words in str(info.value)
    assert '\n' not in str(info.value)


def test_gamma_zero_discharges_the_stack_without_inverting() -> None:
    circuit = CircuitParams(circuit='sshi_parallel', gamma=0.0, dc_load='battery', battery_v=100.0)
    sine = SineExcitation(1000.0, 2.0)
    force = sine.force(np.arange(1001) * H)[:, None]
    frame = CircuitSimulator(build_circuit_model(build_force_driven_model(LINEAR, 0.0), circuit), H).advance(force)
    v = frame.output('voltage')
    ring = int(np.flatnonzero(frame.events > 0)[0])  # a quarter period (0.65 ms): inside one interval
    assert abs(v[ring]) < 0.02 * abs(v[ring - 1])  # discharged to about 0, not inverted
    switch = float(frame.energy[ring, 5])  # the inductor's energy, burnt in the switch
    assert switch == pytest.approx(0.5 * C_F * v[ring - 1] ** 2, rel=0.05)


def test_the_circuits_study_finds_the_analytic_optimum() -> None:
    """`piezo-bench circuits`' bounded search, hysteresis off: the bridge's best battery voltage
    is Q_a / (2 C_F) and the resistor's best load 1 / (omega C_F), each within 2 %."""
    from piezo_bench.bench.circuits_study import CircuitCase, closed_form_optimum_w, optimise

    q_a = _q_a(1.0)
    bridge = optimise(
        CircuitCase('bridge', 'utm', circuit_options={'diode_drop_v': 0.0, 'diode_resistance_ohm': 0.1}, stack=LINEAR)
    )
    assert bridge.load == pytest.approx(q_a / (2 * C_F), rel=0.02)
    assert bridge.power_w == pytest.approx(closed_form_optimum_w('bridge', 1.0, 2.0, LINEAR), rel=0.02)
    resistor = optimise(CircuitCase('resistive', 'utm', stack=LINEAR))
    assert resistor.load == pytest.approx(1 / (2 * np.pi * 2.0 * C_F), rel=0.02)
    assert resistor.power_w == pytest.approx(closed_form_optimum_w('resistive', 1.0, 2.0, LINEAR), rel=0.02)
    assert resistor.power_w > resistor.paper_power_w  # 21.9 kOhm beats 51.43 kOhm


def test_a_ring_too_short_for_the_step_and_a_doubled_load_are_named() -> None:
    with pytest.raises(ParameterError, match='too short to resolve'):
        simulate_utm(
            SineExcitation(1000.0, 2.0), 1.0, circuit=CircuitParams(circuit='sece', inversion_inductance_h=1e-15)
        )
    from piezo_bench.core import LoadParams

    with pytest.raises(ParameterError, match='give one'):
        simulate_utm(SineExcitation(1000.0, 2.0), 1.0, load=LoadParams(97.78e3), circuit=CircuitParams())


def test_the_port_law_check_scales_with_what_the_current_is_computed_from() -> None:
    """On a 20 V battery the bridge conducts microvolts above its clamp: the law's current
    ``(v_p - V_s - 2 V_D) / (2 R_on)`` is a small difference of large voltages, so the nodes
    hold it to 1e-9 (their CURRENT_TOLERANCE) of those voltages' current, not of itself."""
    params = CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=20.0)
    model = build_circuit_model(build_force_driven_model(TransducerParams(), 0.0), params)
    t = np.arange(2001) * H
    frame = CircuitSimulator(model, H).advance((500.0 * (1.0 - np.cos(2.0 * np.pi * 2.0 * t)))[:, None])
    v, modes, storage, inductor = frame.output('voltage'), frame.modes, frame.storage_voltage, frame.inductor_current
    model_current = frame.output('current')
    assert np.count_nonzero((modes == 1) | (modes == 2)) > 100

    def worst(law: CircuitParams, relative_to_terms: bool) -> float:
        ratios = []
        for a in range(0, t.size, 100):  # the node bench's frames
            s = slice(a, a + 100)
            miss = float(np.max(np.abs(port_current(law, modes[s], v[s], storage[s], inductor[s]) - model_current[s])))
            if relative_to_terms:
                scale = port_current_scale(params, modes[s], v[s], storage[s], inductor[s])
            else:
                scale = float(np.max(np.abs(model_current[s])))
            ratios.append(miss / max(scale, 1e-15))
        return max(ratios)

    assert worst(params, relative_to_terms=True) < 1e-12
    assert worst(params, relative_to_terms=False) > 1e-9  # against the current alone, rounding failed the run
    assert worst(dataclasses.replace(params, diode_resistance_ohm=1.01), relative_to_terms=True) > 1e-9
