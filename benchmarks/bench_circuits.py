"""Speed of the interface circuits against the resistor, in one run (issue 13's targets).

In-process engine, 60 s class C road and a 10-cycle UTM sine at 1 kN 2 Hz, warm (kernels
loaded, each circuit's model built once before timing): seconds per run, best of
``--repeat`` taken in turn, and the ratio of the resistor's time to each circuit's (the
target: >= 0.5).
Then the node bench, 60 s road, resistor and each circuit: whole runs, median of
``--node-repeat`` taken in turn, the ratio circuit / resistor (the target: <= 1.2).

    .venv/bin/python benchmarks/bench_circuits.py [--repeat 3] [--node-repeat 3] [--no-nodes]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

from piezo_bench.core import SineExcitation, simulate_road, simulate_utm
from piezo_bench.core.params import CircuitParams

CIRCUITS = ('resistive', 'bridge', 'sshi_parallel', 'sshi_series', 'sece')


def _best(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def _runs(circuit: CircuitParams) -> tuple[Callable[[], object], Callable[[], object]]:
    """The timed runs of ``circuit``: the 60 s road and the 5 s UTM sine."""
    return (
        lambda: simulate_road(duration_s=60.0, circuit=circuit),
        lambda: simulate_utm(SineExcitation(1000.0, 2.0), 5.0, circuit=circuit),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--node-repeat', type=int, default=3)
    parser.add_argument('--no-nodes', action='store_true')
    args = parser.parse_args()
    simulate_road(duration_s=1.0, circuit=CircuitParams(circuit='sece'))  # load the kernels
    print(
        'in-process engine, warm: seconds per run (best of',
        args.repeat,
        ', the circuits taken in turn) and resistor time / circuit time',
    )
    runs = {name: _runs(CircuitParams(circuit=name)) for name in CIRCUITS}
    for road, utm in runs.values():  # each circuit's model built once before timing
        road()
        utm()
    best: dict[str, list[float]] = {name: [math.inf, math.inf] for name in CIRCUITS}
    for _ in range(args.repeat):  # in turn, so that the machine's drift meets the resistor as the circuits
        for name, pair in runs.items():
            for k, run in enumerate(pair):
                best[name][k] = min(best[name][k], _best(run, 1))
    floor = best['resistive']
    for name in CIRCUITS:
        road, utm = best[name]
        print(
            f'  {name:<14} road 60 s {road:7.3f} s (ratio {floor[0] / road:5.2f})'
            f'   utm 5 s {utm:7.3f} s (ratio {floor[1] / utm:5.2f})'
        )
    if args.no_nodes:
        return
    print(
        'node bench, 60 s class C road: whole command, median of',
        args.node_repeat,
        '(the circuits taken in turn, so that the machine drifts alike for all), and circuit / resistor',
    )
    times: dict[str, list[float]] = {name: [] for name in CIRCUITS}
    for _ in range(args.node_repeat):
        for name in CIRCUITS:
            with tempfile.TemporaryDirectory() as tmp:
                env = dict(os.environ, ROS_LOG_DIR=tmp, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
                command = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--circuit', name]
                started = time.perf_counter()
                subprocess.run(command, check=True, capture_output=True, env=env, timeout=600, cwd=tmp)
                times[name].append(time.perf_counter() - started)
    base = statistics.median(times['resistive'])
    for name in CIRCUITS:
        median = statistics.median(times[name])
        spread = f'{min(times[name]):.2f}-{max(times[name]):.2f}'
        print(f'  {name:<14} {median:7.2f} s ({spread})   ratio {median / base:5.2f}')


if __name__ == '__main__':
    main()
