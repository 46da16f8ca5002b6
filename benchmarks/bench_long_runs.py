"""Cost that stays flat as runs grow (issue 15): peak memory and time per simulated second of
``piezo-bench run road --engine inprocess`` for a 60 s and a 3-hour class C drive.

Each run is its own process (its peak RSS from ``wait4``); the engine's own time comes from
its ``--report-json``. Interleaved, ``--repeat`` rounds. Targets: the 3-hour drive within 2x
the 60 s one's peak memory, at a time per simulated second within 20 % of it.

    .venv/bin/python benchmarks/bench_long_runs.py [--repeat 3] [--long-s 10800]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def _run(duration_s: float, report: Path) -> tuple[float, float]:
    """(peak RSS [MB], engine seconds per simulated second) of one whole command."""
    command = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--engine', 'inprocess']
    command += ['--duration-s', f'{duration_s:g}', '--report-json', str(report)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        msg = f'{" ".join(command)} failed: {proc.stderr.read().decode() if proc.stderr else ""}'
        raise RuntimeError(msg)
    data = json.loads(report.read_text())
    return usage.ru_maxrss / 1024, data['engine_wall_time_s'] / data['duration_s']


def _warm_per_second(duration_s: float, repeat: int) -> float:
    """The engine's seconds per simulated second in this process, kernels loaded: median of ``repeat``."""
    from piezo_bench.core import RoadParams, simulate_road

    simulate_road(RoadParams(), 1.0, keep_signals=False)
    runs = [simulate_road(RoadParams(), duration_s, keep_signals=False).wall_time_s for _ in range(repeat)]
    return statistics.median(runs) / duration_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--long-s', type=float, default=10800.0)
    args = parser.parse_args()
    durations = (60.0, args.long_s)
    results: dict[float, list[tuple[float, float]]] = {d: [] for d in durations}
    with tempfile.TemporaryDirectory() as tmp:
        _run(60.0, Path(tmp) / 'warm.json')  # numba's cache, the OS's file cache
        for _ in range(args.repeat):
            for d in durations:
                results[d].append(_run(d, Path(tmp) / 'report.json'))
    print(f'run road --engine inprocess, class C, medians of {args.repeat} (each run its own process)')
    medians = {}
    for d in durations:
        peak = statistics.median(r[0] for r in results[d])
        per_s = statistics.median(r[1] for r in results[d])
        medians[d] = (peak, per_s)
        print(f'  {d:>8.0f} s simulated: peak RSS {peak:6.1f} MB, engine {1e3 * per_s:6.3f} ms per simulated second')
    (peak_short, per_short), (peak_long, per_long) = medians[durations[0]], medians[durations[1]]
    print(f'  peak memory, long / 60 s:              {peak_long / peak_short:5.2f}x (target <= 2)')
    print(f'  time per simulated second, long / 60 s: {per_long / per_short:5.2f}x (target <= 1.2)')
    print("  (a command's engine time includes loading the kernels, once; warm, in one process:)")
    warm = {d: _warm_per_second(d, 5 if d <= 600 else args.repeat) for d in durations}
    for d in durations:
        print(f'  {d:>8.0f} s simulated, warm: engine {1e3 * warm[d]:6.3f} ms per simulated second')
    print(f'  warm time per simulated second, long / 60 s: {warm[durations[1]] / warm[durations[0]]:5.2f}x')


if __name__ == '__main__':
    main()
