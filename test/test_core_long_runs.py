"""Long roads in flat memory: `simulate_road(keep_signals=False)` runs in pieces to the same report."""

from __future__ import annotations

import tracemalloc
from typing import Any

import numpy as np
import pytest

from piezo_bench.core import RoadParams, simulate_road
from piezo_bench.core.efficiency import _RunningSimpson
from piezo_bench.core.integrate import simpson_integral
from piezo_bench.core.params import CircuitParams


def _assert_same(whole: Any, pieces: Any, scale: float, path: str = '') -> None:
    """Equal to rounding: 1e-12 relative, or 1e-12 of ``scale`` for the residuals (differences)."""
    if isinstance(whole, dict):
        assert set(whole) == set(pieces), path
        for key in whole:
            _assert_same(whole[key], pieces[key], scale, f'{path}.{key}')
    elif isinstance(whole, float):
        if 'residual' in path:
            assert abs(whole - pieces) <= 1e-12 * scale, path
        else:
            assert pieces == pytest.approx(whole, rel=1e-12, abs=1e-300), path
    else:
        assert whole == pieces, path


@pytest.mark.parametrize('pieces', [[5, 7, 2, 9, 1, 13], [2], [1, 1, 1, 4], [3, 3, 3, 3], [1000, 1]])
def test_simpsons_rule_in_pieces_equals_the_whole(pieces: list[int]) -> None:
    y = np.sin(np.linspace(0.0, 7.0, sum(pieces))) + np.linspace(0.0, 1.0, sum(pieces)) ** 3
    running = _RunningSimpson(1e-3)
    for chunk in np.split(y, np.cumsum(pieces)[:-1]):
        running.add(chunk)
    assert running.value() == pytest.approx(simpson_integral(y, 1e-3), rel=1e-13, abs=1e-15)


@pytest.mark.parametrize(
    'circuit',
    [None, CircuitParams(circuit='bridge'), CircuitParams(circuit='sshi_series', dc_load='sensor')],
    ids=['resistor', 'bridge', 'sshi_series-sensor'],
)
def test_a_road_in_pieces_keeps_no_signals_and_reports_what_the_whole_road_does(
    circuit: CircuitParams | None,
) -> None:
    road = RoadParams(road_class='D', seed=6)
    whole = simulate_road(road, 12.0, circuit=circuit)
    pieces = simulate_road(road, 12.0, circuit=circuit, keep_signals=False, chunk_samples=2999)
    assert pieces.signals == {}
    scale = whole.report.energy_balance.mechanical_net_J
    _assert_same(whole.report.to_dict(), pieces.report.to_dict(), scale)
    _assert_same(whole.circuit, pieces.circuit, scale)
    assert pieces.parameters['adc_clipped_samples'] == whole.parameters['adc_clipped_samples']
    assert pieces.report.energy_balance.relative_residual < 1e-4  # the balance still closes


def test_a_short_road_without_signals_is_the_whole_road_bit_for_bit() -> None:
    whole = simulate_road(RoadParams(seed=2), 3.0)
    bare = simulate_road(RoadParams(seed=2), 3.0, keep_signals=False)
    assert bare.signals == {}
    assert bare.report == whole.report


def _peak_traced_bytes(duration_s: float, **kwargs: Any) -> int:
    tracemalloc.start()
    try:
        simulate_road(RoadParams(seed=1), duration_s, **kwargs)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_stays_flat_however_long_the_road() -> None:
    """Four times the road in pieces of the same size: about the same peak; kept signals grow."""
    simulate_road(RoadParams(seed=1), 20.0, keep_signals=False, chunk_samples=5000)  # caches filled, not measured
    short = _peak_traced_bytes(20.0, keep_signals=False, chunk_samples=5000)
    long = _peak_traced_bytes(80.0, keep_signals=False, chunk_samples=5000)
    kept = _peak_traced_bytes(80.0)
    assert long < 1.25 * short
    assert kept > 3 * long


def test_a_bad_piece_size_is_named() -> None:
    with pytest.raises(ValueError, match='chunk_samples must be an integer >= 100, got 99'):
        simulate_road(RoadParams(), 200.0, keep_signals=False, chunk_samples=99)
