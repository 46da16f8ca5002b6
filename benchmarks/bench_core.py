"""Speed of the in-process engines: real-time factors measured side by side in one run.

Usage: python benchmarks/bench_core.py [--repeats 7]

Each figure is the median of ``--repeats`` runs after one warm-up (which loads the compiled
kernels, or has numba compile them where the install did not).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from piezo_bench.core import (
    LoadParams,
    QuarterCarParams,
    RoadGenerator,
    RoadParams,
    SineExcitation,
    StepSimulator,
    TransducerParams,
    build_road_model,
    simulate_road,
    simulate_utm,
)

DURATION_S = 60.0


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeats', type=int, default=7)
    args = parser.parse_args()

    road = RoadParams(road_class='C', seed=1)
    n = int(DURATION_S * road.sample_rate_hz) + 1
    heights = RoadGenerator(road).generate(n).height[:, None]
    model = build_road_model(QuarterCarParams(), TransducerParams(), LoadParams().conductance_s)

    def stepping_only() -> None:
        StepSimulator(model, 1e-3).advance(heights)

    cases: list[tuple[str, Callable[[], object]]] = [
        ('simulate_road, 60 s class C (road, stepping, DAQ, report)', lambda: simulate_road(road, DURATION_S)),
        ('  of which: road generation', lambda: RoadGenerator(road).generate(n)),
        ('  of which: discretisation + exact stepping', stepping_only),
        (
            'simulate_utm, 60 s sine 1 kN 2 Hz (all of it)',
            lambda: simulate_utm(SineExcitation(1000.0, 2.0), DURATION_S),
        ),
    ]
    print(f'{"case":<62} {"wall (ms)":>10} {"x real time":>12}')
    results = {}
    for label, fn in cases:
        wall = _median_time(fn, args.repeats)
        results[label] = wall
        print(f'{label:<62} {wall * 1e3:>10.1f} {DURATION_S / wall:>12.0f}')
    road_wall = results[cases[0][0]]
    utm_wall = results[cases[3][0]]
    print(f'\nsimulate_road / simulate_utm wall-time ratio: {road_wall / utm_wall:.2f}')
    print(f'per exact step (stepping only): {results[cases[2][0]] / n * 1e6:.2f} us')
    print(f'numpy {np.__version__}')


if __name__ == '__main__':
    main()
