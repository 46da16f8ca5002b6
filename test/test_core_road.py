"""ISO 8608 road generator against the standard's PSD (MODEL.md section 7)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from piezo_bench.core import ParameterError, ProfileRoad, RoadGenerator, RoadParams, iso8608_psd, spatial_psd

BAND = (0.05, 2.8)  # cycles/m, where MODEL.md requires the 10 % match


def _band_ratios(params: RoadParams, seconds: float) -> np.ndarray:
    """Welch PSD over G_d, averaged in third-octave bands across 0.05-2.8 cycles/m."""
    gen = RoadGenerator(params)
    height = gen.generate(int(seconds * params.sample_rate_hz)).height
    n, g = spatial_psd(height, params.sample_rate_hz, params.speed_m_per_s, segment_m=400.0)
    edges = np.geomspace(BAND[0], BAND[1], 18)
    ratios = []
    for lo, hi in itertools.pairwise(edges):
        sel = (n >= lo) & (n < hi)
        assert np.count_nonzero(sel) >= 2
        ratios.append(np.mean(g[sel]) / np.mean(iso8608_psd(params, n[sel])))
    return np.array(ratios)


@pytest.mark.parametrize('road_class', ['A', 'B', 'C', 'D', 'E'])
def test_welch_psd_matches_iso8608_within_10_percent(road_class: str) -> None:
    ratios = _band_ratios(RoadParams(road_class=road_class, seed=11), seconds=3000.0)
    np.testing.assert_allclose(ratios, 1.0, rtol=0.10)


@pytest.mark.parametrize('waviness', [1.5, 2.5, 3.0])
def test_other_waviness_matches_its_psd(waviness: float) -> None:
    ratios = _band_ratios(RoadParams(road_class='C', waviness=waviness, seed=3), seconds=3000.0)
    np.testing.assert_allclose(ratios, 1.0, rtol=0.10)


def test_class_scales_variance_by_four() -> None:
    """Each class step is a factor 4 in S0, so a factor 2 in the profile's RMS (same seed)."""
    heights = [RoadGenerator(RoadParams(road_class=c, seed=5)).generate(20000).height for c in 'ABC']
    np.testing.assert_allclose(heights[1], 2.0 * heights[0], rtol=1e-12)
    np.testing.assert_allclose(heights[2], 2.0 * heights[1], rtol=1e-12)


def test_same_seed_same_profile_other_seed_other_profile() -> None:
    a = RoadGenerator(RoadParams(seed=7)).generate(5000).height
    b = RoadGenerator(RoadParams(seed=7)).generate(5000).height
    c = RoadGenerator(RoadParams(seed=8)).generate(5000).height
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-4


@pytest.mark.parametrize('waviness', [1.5, 2.0, 2.5])
def test_framewise_generation_equals_one_shot(waviness: float) -> None:
    params = RoadParams(seed=2, waviness=waviness)
    one_shot = RoadGenerator(params).generate(1000)
    gen = RoadGenerator(params)
    frames = [gen.generate(n) for n in (1, 99, 100, 300, 7, 493)]
    np.testing.assert_array_equal(np.concatenate([f.height for f in frames]), one_shot.height)
    np.testing.assert_array_equal(np.concatenate([f.rate for f in frames]), one_shot.rate)


def test_rate_is_the_slope_of_the_piecewise_linear_profile() -> None:
    frame = RoadGenerator(RoadParams()).generate(500)
    np.testing.assert_allclose(frame.rate[1:], np.diff(frame.height) * 1000.0, rtol=1e-12)


def test_profile_road_resamples_and_refuses_to_extrapolate() -> None:
    t = np.array([0.0, 0.5, 1.0])
    x = np.array([0.0, 0.01, 0.0])
    road = ProfileRoad(t, x, sample_rate_hz=1000.0)
    frame = road.generate(1001)
    assert frame.height[250] == pytest.approx(0.005)
    assert frame.height[500] == pytest.approx(0.01)
    with pytest.raises(ParameterError, match=r'covers 1\.000 s'):
        road.generate(1)


def test_profile_road_rejects_unordered_time() -> None:
    with pytest.raises(ParameterError, match='row 2'):
        ProfileRoad(np.array([0.0, 1.0, 1.0]), np.zeros(3))
