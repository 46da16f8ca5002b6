"""Time to first result of the in-process engine, against the interpreter's floor (issue 15).

Interleaved, ``--repeat`` rounds: ``python -c "import numpy"`` (the floor), then the whole
``piezo-bench run road --engine inprocess`` command (60 s class C road, interpreter start
to exit), and the engine's own time from its ``--report-json``. Prints medians and the
ratio command / floor (the issue's target: at most 4). The first run of the benchmark is
printed apart, against the second: run right after ``scripts/setup.sh`` on a fresh clone,
it is the user's first run after set-up (target: within 20 % of the second; the set-up
leaves the kernels compiled).

    .venv/bin/python benchmarks/bench_first_result.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, timeout=600)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args()
    floor, command, engine = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / 'report.json'
        run = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--engine', 'inprocess']
        run += ['--report-json', str(report)]
        first = _timed(run)  # numba's cache, the OS's file cache: the first run after set-up
        second = _timed(run)
        for _ in range(args.repeat):
            floor.append(_timed([sys.executable, '-c', 'import numpy']))
            command.append(_timed(run))
            engine.append(float(json.loads(report.read_text())['engine_wall_time_s']))
    f, c, e = (statistics.median(x) for x in (floor, command, engine))
    print(f'floor, python -c "import numpy":         {f:6.3f} s (median of {args.repeat})')
    print(f'run road --engine inprocess, whole:      {c:6.3f} s   {c / f:5.1f}x the floor (target <= 4)')
    print(f'  of which the engine (its report says): {e:6.3f} s   {60.0 / e:5.0f}x real time')
    print(f'first run of this benchmark:             {first:6.3f} s   {first / second:5.2f}x the second (target 1.2)')


if __name__ == '__main__':
    main()
