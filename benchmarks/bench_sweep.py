"""Sweep throughput on local Dask clusters, against the warm engine without Dask (issue 14).

Each round measures, on 60 s class C roads (a seed per cell), one after another:

- floor 1: the in-process engine, warm, cell after cell in one process (what a cell costs
  with no scheduling at all);
- floor 2: two such processes side by side, half the cells each (what two cores of this
  machine give two engines, with no Dask: the ceiling of the two-worker speed-up);
- ``run_sweep`` of the same cells on a `LocalCluster` of 1, then 2 worker processes, into a
  fresh Parquet folder each (what ``piezo-bench sweep`` does).

It prints cells per second and the per-cell overhead, ``sweep time / cells - floor 1``. The
sweep time is the cluster at work: from the first task's submission to the last row
stored; the cluster's start-up (once per sweep, not per cell) is printed beside it, and the
overhead with it spread over the cells. Scheduling's share is the workers' time at work
that their cells (``cell_wall_time_s`` of the rows) did not take. Targets: 2 workers >= 1.7x
one; overhead < 10 ms per cell; scheduling < 5 % of the work. Medians over the rounds.

    .venv/bin/python benchmarks/bench_sweep.py [--cells 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import tempfile
import time
from pathlib import Path

from piezo_bench.bench.scenario import run_inprocess
from piezo_bench.bench.study import Cell, Study, expand, parse_study
from piezo_bench.bench.sweep import ResultStore, run_sweep


def _study(cells: int) -> Study:
    document = {
        'scenario': 'road',
        'fixed': {'duration_s': 60.0, 'road_class': 'C'},
        'grid': {'seed': list(range(cells))},
    }
    return parse_study(document, Path.cwd(), 'bench_sweep')


def _engine_s(cells: list[Cell], barrier: object | None = None) -> float:
    """Seconds for ``cells`` in this process, warm (after three cells); from the barrier, if given."""
    for cell in cells[:3]:
        run_inprocess(cell.config)
    if barrier is not None:
        barrier.wait()  # type: ignore[attr-defined]
    started = time.perf_counter()
    for cell in cells:
        run_inprocess(cell.config)
    return time.perf_counter() - started


def _half(args: tuple[int, int, object]) -> float:
    n, which, barrier = args
    return _engine_s(expand(_study(n))[which::2], barrier)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--cells', type=int, default=200)
    parser.add_argument('--rounds', type=int, default=3)
    args = parser.parse_args()
    study = _study(args.cells)
    cells = expand(study)
    n = len(cells)
    context = multiprocessing.get_context('spawn')
    names = ('floor1', 'floor2', 'sweep1', 'sweep2', 'startup1', 'startup2', 'share1', 'share2', 'whole1')
    rows: dict[str, list[float]] = {k: [] for k in names}
    print(f'{n} cells of a 60 s class C road, {args.rounds} rounds')
    for round_ in range(1, args.rounds + 1):
        floor1 = n / _engine_s(cells)
        with context.Manager() as manager, context.Pool(2) as pool:
            barrier = manager.Barrier(2)
            floor2 = n / max(pool.map(_half, [(n, 0, barrier), (n, 1, barrier)]))
        rates, startups, shares = {}, {}, {}
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as folder:
                outcome = run_sweep(study, Path(folder) / 'rows', workers=workers)
                in_cells = sum(ResultStore(Path(folder) / 'rows').read().column('cell_wall_time_s').to_pylist())
            assert outcome.computed == n, outcome
            rates[workers] = n / outcome.work_s
            startups[workers] = outcome.wall_s - outcome.work_s
            shares[workers] = 1.0 - in_cells / (outcome.work_s * workers)  # the workers' time outside cells
        for key, value in (('floor1', floor1), ('floor2', floor2), ('sweep1', rates[1]), ('sweep2', rates[2])):
            rows[key].append(value)
        rows['startup1'].append(startups[1])
        rows['startup2'].append(startups[2])
        rows['share1'].append(shares[1])
        rows['share2'].append(shares[2])
        rows['whole1'].append(1e3 * (1 / rates[1] + startups[1] / n) - 1e3 / floor1)
        print(
            f'round {round_}: cells/s: engine {floor1:5.1f}, two engines {floor2:5.1f} ({floor2 / floor1:.2f}x); '
            f'sweep 1 worker {rates[1]:5.1f}, 2 workers {rates[2]:5.1f} ({rates[2] / rates[1]:.2f}x); '
            f'overhead {1e3 / rates[1] - 1e3 / floor1:+.1f} ms/cell'
        )
    m = {k: statistics.median(v) for k, v in rows.items()}
    print(f'medians of {args.rounds}:')
    print(
        f'  floor 1, the warm engine in one process:   {m["floor1"]:5.1f} cells/s ({1e3 / m["floor1"]:.1f} ms a cell)'
    )
    print(f'  floor 2, two engine processes, no Dask:    {m["floor2"]:5.1f} cells/s ({m["floor2"] / m["floor1"]:.2f}x)')
    print(f'  sweep, 1 local worker:                     {m["sweep1"]:5.1f} cells/s (start-up {m["startup1"]:.2f} s)')
    print(f'  sweep, 2 local workers:                    {m["sweep2"]:5.1f} cells/s (start-up {m["startup2"]:.2f} s)')
    overhead = 1e3 / m['sweep1'] - 1e3 / m['floor1']
    print(f'  per-cell overhead, 1 worker: {overhead:+.1f} ms (target < 10 ms)')
    print(f'    with the cluster start-up spread over the {n} cells: {m["whole1"]:+.1f} ms')
    print(
        f'  scheduling: the workers spent {100 * m["share1"]:.1f} % (1 worker), {100 * m["share2"]:.1f} % '
        '(2 workers) of the time at work outside their cells (target < 5 %)'
    )
    print(
        f'  2 workers / 1 worker: {m["sweep2"] / m["sweep1"]:.2f}x (target >= 1.7; '
        f'the machine gives two engines {m["floor2"] / m["floor1"]:.2f}x)'
    )


if __name__ == '__main__':
    main()
