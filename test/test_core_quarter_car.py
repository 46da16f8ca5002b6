"""Quarter car (MODEL.md section 6) against the analytic 2-DOF response, and full road runs."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_bench.core import (
    ProfileRoad,
    QuarterCarParams,
    QuarterCarPlant,
    RoadGenerator,
    RoadParams,
    StackLaw,
    TransducerParams,
    rigid_stack_transfer,
    simulate_road,
    simulate_road_split,
)

H = 1e-3
CAR = QuarterCarParams()


def _steady_response(signal: np.ndarray, t: np.ndarray, f_hz: float) -> complex:
    basis = np.column_stack([np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t), np.ones_like(t)])
    (c, s, _), *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return complex(c, -s)


FREQS = [0.5, 1.0, 1.6, 3.0, 7.0, 10.5, 20.0]


@pytest.mark.parametrize('f_hz', FREQS)
def test_rigid_stack_plant_matches_the_2dof_transfer_function(f_hz: float) -> None:
    periods = max(8, int(np.ceil(8 * f_hz)))
    t = np.arange(0, round((periods / f_hz + 8.0) / H) + 1) * H
    road = 0.01 * np.sin(2 * np.pi * f_hz * t)
    plant = QuarterCarPlant(CAR, H)
    frame = plant.advance(road)
    tail = t >= 8.0  # transients of the body mode (~1 Hz, zeta ~0.3) are gone
    response = _steady_response(frame.sprung_displacement[tail], t[tail], f_hz) / complex(0.0, -0.01)
    expected = complex(rigid_stack_transfer(CAR, np.array([f_hz]))[0])
    assert abs(response) == pytest.approx(abs(expected), rel=2e-3)
    assert np.angle(response / expected) == pytest.approx(0.0, abs=2e-3)


@pytest.mark.parametrize('f_hz', [1.0, 10.5])
def test_tightly_coupled_road_model_with_stiff_stack_is_the_rigid_car(f_hz: float) -> None:
    """The stack is 5000x stiffer than the spring: the car barely notices it."""
    t = np.arange(0, 12001) * H
    road = ProfileRoad(t, 0.01 * np.sin(2 * np.pi * f_hz * t))
    result = simulate_road(road, duration_s=12.0)
    tail = t >= 8.0
    response = _steady_response(result.signals['sprung_displacement'][tail], t[tail], f_hz) / complex(0.0, -0.01)
    expected = complex(rigid_stack_transfer(CAR, np.array([f_hz]))[0])
    assert abs(response / expected - 1.0) < 2e-3
    # force on the stack is the strut force: compression x = F / k_eff, micro-metres
    assert np.max(np.abs(result.signals['displacement'])) < 20e-6


def test_stiffer_stack_converges_to_the_rigid_car() -> None:
    """The car's deviation from the rigid-stack car scales with the stack's compliance.

    At 10.5 Hz the 51 kOhm load is nearly open (omega R C ~ 11), so the compliance is
    1 / (k + T^2 / C): the deviation shrinks by the ratio of open-circuit stiffnesses.
    """
    t = np.arange(0, 6001) * H
    heights = 0.01 * np.sin(2 * np.pi * 10.5 * t)
    rigid = QuarterCarPlant(CAR, H).advance(heights).sprung_displacement
    deviations = []
    stacks = [TransducerParams(stiffness_n_per_m=2.596e8 * factor) for factor in (1.0, 10.0)]
    for stack in stacks:
        x2 = simulate_road(ProfileRoad(t, heights), duration_s=6.0, transducer=stack).signals['sprung_displacement']
        deviations.append(np.max(np.abs(x2 - rigid)) / np.max(np.abs(rigid)))
    assert deviations[0] < 1e-3  # ~k2 / k
    expected = stacks[1].open_circuit_stiffness_n_per_m / stacks[0].open_circuit_stiffness_n_per_m
    assert deviations[0] / deviations[1] == pytest.approx(expected, rel=0.05)


def test_energy_balance_closes_over_a_60_s_class_c_road() -> None:
    result = simulate_road(RoadParams(road_class='C', seed=1), duration_s=60.0)
    balance = result.report.energy_balance
    assert balance.relative_residual < 5e-3
    for term in (balance.electrical_J, balance.damping_J, balance.hysteresis_J):
        assert term > 0.0
    assert result.report.ideal.eta_NP < 1.0


def test_halving_the_step_changes_road_p_ele_by_less_than_half_a_percent() -> None:
    p1 = simulate_road(RoadParams(seed=4), duration_s=20.0, substeps=1).report.ideal.P_ele_W
    p2 = simulate_road(RoadParams(seed=4), duration_s=20.0, substeps=2).report.ideal.P_ele_W
    assert abs(p2 / p1 - 1.0) < 5e-3


def test_harvested_power_scales_with_road_roughness() -> None:
    """Linear plant, one S0 factor of 4 per class: P_ele scales by about 4 (hysteresis bends it)."""
    p = [simulate_road(RoadParams(road_class=c, seed=2), duration_s=20.0).report.ideal.P_ele_W for c in 'CD']
    assert 3.0 < p[1] / p[0] < 4.5


def test_frame_split_coupling_agrees_with_the_tight_engine() -> None:
    """The node bench's scheme (stack law + residual force one frame late) changes < 0.5 %."""
    tight = simulate_road(RoadParams(seed=3), duration_s=30.0).report.ideal
    split = simulate_road_split(RoadParams(seed=3), duration_s=30.0).report.ideal
    for name in ('P_ele_W', 'P_mec_net_W', 'P_mec_in_W', 'eta_NP'):
        assert getattr(split, name) == pytest.approx(getattr(tight, name), rel=5e-3), name


def test_the_announced_stack_law_carries_nearly_all_of_the_force() -> None:
    """Without the residual force the car with the stack law is within 5 % of the exact force:
    the part that travels one frame late is a small correction."""
    t = np.arange(0, 10001) * H
    heights = RoadGenerator(RoadParams(seed=3)).generate(t.size).height
    tight = simulate_road(ProfileRoad(t, heights), duration_s=10.0)
    law = StackLaw.of(TransducerParams())
    rigid_law_force = QuarterCarPlant(CAR, H, law).advance(heights).force  # residual ignored
    # the residual force is a small correction on the stack law's own force
    assert np.max(np.abs(rigid_law_force - tight.signals['force'])) < 0.05 * np.max(np.abs(tight.signals['force']))


def test_the_residual_lag_is_honoured_and_cheap() -> None:
    """One or two frames of lag both reach the residual force into the car, and differ < 1e-4."""
    road = RoadParams(seed=4)
    one = simulate_road_split(road, duration_s=8.0, residual_lag_frames=1).report.ideal
    two = simulate_road_split(road, duration_s=8.0, residual_lag_frames=2).report.ideal
    assert one.P_ele_W != two.P_ele_W
    assert two.P_ele_W == pytest.approx(one.P_ele_W, rel=1e-4)
