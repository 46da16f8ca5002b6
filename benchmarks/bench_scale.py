"""Issue 15 in one run: time to first result, node start-up, the composed bench, long runs.

Runs, one after another, each beside the floor it is measured against in the same run:

- `bench_first_result.py`: the whole ``run road --engine inprocess`` command against
  ``python -c "import numpy"``, and the first run against the second;
- `bench_nodes.py`: the node bench's and the composed bench's start-up against bare rclpy
  processes, and every engine's real-time factor;
- `bench_long_runs.py`: peak memory and time per simulated second of a 3-hour drive
  against a 60 s one.

Run it first thing after ``scripts/setup.sh`` on a fresh clone: the first run it times is
then the user's first run after set-up.

    .venv/bin/python benchmarks/bench_scale.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    repeats = str(args.repeats)
    for script, options in (
        ('bench_first_result.py', ['--repeat', str(max(5, args.repeats))]),
        ('bench_nodes.py', ['--repeats', repeats]),
        ('bench_long_runs.py', ['--repeat', repeats]),
    ):
        print(f'== {script} {" ".join(options)}', flush=True)
        subprocess.run([sys.executable, str(HERE / script), *options], check=True)
        print(flush=True)


if __name__ == '__main__':
    main()
