"""The paper's experiments: what the bench reproduces, checked against the published values."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from piezo_bench.bench.paper import PAPER, sweep


@pytest.fixture(scope='module')
def quick_sweep():  # type: ignore[no-untyped-def]
    return sweep(quick=True, workers=2)


def test_table_8_mechanical_power_and_efficiency_as_measured(quick_sweep) -> None:  # type: ignore[no-untyped-def]
    """Through the lab's filters the bench finds the paper's P_mec and eta_NP on roads A-C."""
    _, _, roads = quick_sweep
    for index in (0, 1, 2):
        runs = roads[index]
        p_mec = sum(r['measured']['P_mec_in_W'] for r in runs) / len(runs) * 1e3
        eta = sum(r['measured']['eta_NP'] for r in runs) / len(runs) * 1e2
        _, paper_mec, paper_eta = PAPER['road'][(float(index),)]
        assert p_mec == pytest.approx(paper_mec, rel=0.15), index
        assert eta == pytest.approx(paper_eta, rel=0.15), index


def test_table_8_harvested_power_scales_with_roughness(quick_sweep) -> None:  # type: ignore[no-untyped-def]
    _, _, roads = quick_sweep
    p = [sum(r['ideal']['P_ele_W'] for r in roads[i]) / len(roads[i]) for i in range(5)]
    ratios = [b / a for a, b in itertools.pairwise(p)]
    assert all(3.0 < ratio < 5.0 for ratio in ratios)  # S0 x 4 per class
    assert p[2] * 1e3 == pytest.approx(PAPER['road'][(2.0,)][0], rel=0.15)  # class C, 0.477 mW


def test_step_peak_power_as_in_table_1(quick_sweep) -> None:  # type: ignore[no-untyped-def]
    step, _, _ = quick_sweep
    ours = step[(1.0, 51.43)]['measured']['P_ele_peak_W'] * 1e3
    assert ours == pytest.approx(PAPER['step'][(1.0, 51.43)][1], rel=0.15)  # 2.386 mW


def test_sine_efficiency_peaks_at_a_few_percent(quick_sweep) -> None:  # type: ignore[no-untyped-def]
    """The paper's maximum eta_P is 4.9 %; the bench's sine maximum is of that order."""
    _, sine, _ = quick_sweep
    best = max(r['measured']['eta_P'] for r in sine.values()) * 1e2
    assert 3.0 < best < 6.0


def test_paper_command_prints_every_table_and_writes_the_maps(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, '-m', 'piezo_bench.bench.cli', 'paper', '--quick', '--out', str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    for heading in ('Tables 1 and 2', 'Tables 3 and 4', 'Table 8'):
        assert heading in result.stdout
    assert (tmp_path / 'efficiency_maps.png').read_bytes()[:4] == b'\x89PNG'
