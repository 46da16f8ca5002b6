"""Two versions of the code side by side: recorded 60 s road runs, alternating run by run.

Usage::

    git archive OLD_COMMIT | tar -x -C /tmp/old        # any source trees of this package
    python benchmarks/bench_compare.py /tmp/old . --repeats 10

Each run is one process (`BenchRunner` with the recorder, 60 s class C road) importing the
package from the tree given, with the trees taken in turn, so that the machine's drift
(1.5-2x within hours here) falls on all of them alike. Prints per tree the median run time
(go signal to report) and its real-time factor, every run, the median start-up and the
nodes' CPU per 100-sample frame. Build each tree's kernels first
(``pip install -e TREE`` compiles them; a tree on PYTHONPATH alone falls back to numba's JIT,
which compiles them at its first run).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, pathlib, sys, tempfile
from piezo_bench.bench.runner import BenchRunner
from piezo_bench.bench.scenario import RunConfig
config = RunConfig(scenario='road', duration_s=60.0)
bag = pathlib.Path(tempfile.mkdtemp(prefix='bench_compare_')) / 'bag'
outcome = BenchRunner(
    'road', config.node_overrides(), bag=bag, domain_id=int(sys.argv[1]), total_frames=config.total_frames()
).run()
cpu = sum(v for v in outcome.node_cpu_s.values() if v is not None) * 1e3 / config.total_frames()
print(json.dumps([outcome.run_wall_s, outcome.startup_s, cpu]))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('trees', type=Path, nargs='+', help='source trees (folders holding piezo_bench/)')
    parser.add_argument('--repeats', type=int, default=6)
    args = parser.parse_args()
    results: dict[Path, list[list[float]]] = {tree: [] for tree in args.trees}
    for _ in range(args.repeats):
        for index, tree in enumerate(args.trees):
            env = {**os.environ, 'PYTHONPATH': str(tree.resolve())}
            done = subprocess.run(
                [sys.executable, '-c', CHILD, str(30 + index)], env=env, cwd=tree, capture_output=True, text=True
            )
            if done.returncode != 0:
                print(f'{tree}: a run failed: {done.stderr.strip().splitlines()[-1:]}', file=sys.stderr)
                continue
            results[tree].append(json.loads(done.stdout.strip().splitlines()[-1]))
    print(f'recorded 60 s class C road, 1 kHz, 100-sample frames; {args.repeats} runs per tree, alternating')
    for tree, rows in results.items():
        if not rows:
            continue
        run = statistics.median(r[0] for r in rows)
        print(
            f'{tree!s:<24} run {run:.3f} s ({60.0 / run:.0f}x)  runs {", ".join(f"{r[0]:.2f}" for r in rows)}  '
            f'start-up {statistics.median(r[1] for r in rows):.2f} s  '
            f'CPU per frame {statistics.median(r[2] for r in rows):.3f} ms'
        )


if __name__ == '__main__':
    main()
