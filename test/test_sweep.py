"""Studies: the study file, and `piezo-bench sweep` on real Dask processes into Parquet.

The cluster tests start ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (the
venv's own ``dask`` command) and stop them, by PID, when they end.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

from piezo_bench.bench.study import FIGURES, load_study, parse_study
from piezo_bench.bench.sweep import ResultStore, batches_of
from piezo_bench.core import ParameterError
from piezo_bench.csvio import InputFileError

DASK = str(Path(sys.executable).with_name('dask'))
CLI = [sys.executable, '-m', 'piezo_bench.bench.cli']

GRID_40 = """
    name: grid40
    scenario: road
    fixed: {duration_s: 2.0}
    grid:
      road_class: [A, B, C, D]
      speed_kmh: [30.0, 50.0]
      load_kohm: [20.0, 51.43, 100.0, 150.0, 200.0]
"""
MONTE_CARLO = """
    name: mc
    seed: {seed}
    scenario: road
    fixed: {{duration_s: 1.0, road_class: C}}
    grid:
      speed_kmh: [40.0, 60.0]
    random:
      samples: 3
      axes:
        stack.coupling_n_per_v: {{distribution: normal, mean: 10.698, std: 0.3}}
        load_kohm: {{distribution: uniform, low: 30.0, high: 80.0}}
"""


def _study(tmp_path: Path, text: str, name: str = 'study.yaml') -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding='utf-8')
    return path


def _sweep(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, 'sweep', *args], capture_output=True, text=True, timeout=timeout, check=False)


def _stop(processes: list[subprocess.Popen[bytes]]) -> None:
    for process in processes:
        if process.poll() is None:
            process.terminate()
    for process in processes:
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class DaskCluster:
    """A ``dask scheduler`` and its ``dask worker`` processes on 127.0.0.1, all started here."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.scheduler_file = folder / 'scheduler.json'
        self.processes: list[subprocess.Popen[bytes]] = []
        self.workers: list[subprocess.Popen[bytes]] = []
        self._log = (folder / 'dask.log').open('ab')

    def start_scheduler(self) -> None:
        command = [DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard']
        self._start([*command, '--scheduler-file', str(self.scheduler_file)])
        deadline = time.monotonic() + 60
        while not self.scheduler_file.exists() or not self.scheduler_file.read_text():
            assert time.monotonic() < deadline, 'the dask scheduler wrote no scheduler file'
            time.sleep(0.1)

    @property
    def address(self) -> str:
        return str(json.loads(self.scheduler_file.read_text())['address'])

    def start_workers(self, n: int) -> None:
        """``n`` more workers without nannies (a worker is one process: its PID is the worker)."""
        for _ in range(n):
            command = [DASK, 'worker', '--scheduler-file', str(self.scheduler_file), '--host', '127.0.0.1']
            self.workers.append(self._start([*command, '--nthreads', '1', '--no-nanny', '--no-dashboard']))
        self.wait_for_workers(sum(w.poll() is None for w in self.workers))

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout='30s') as client:
            client.wait_for_workers(n, timeout=60)

    def _start(self, command: list[str]) -> subprocess.Popen[bytes]:
        process = subprocess.Popen(command, stdout=self._log, stderr=subprocess.STDOUT, cwd=self.folder)
        self.processes.append(process)
        return process

    def stop(self) -> None:
        _stop(self.processes)
        self._log.close()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    folder = tmp_path / 'cluster'
    folder.mkdir()
    started = DaskCluster(folder)
    try:
        started.start_scheduler()
        started.start_workers(2)
        yield started
    finally:
        started.stop()


def _figures(row: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in row.items() if k.split('.')[0] in ('ideal', 'measured', 'energy_balance', 'circuit')}


# --- the study file -----------------------------------------------------------------------


def test_grid_and_draws_make_the_cells_in_order(tmp_path: Path) -> None:
    study = load_study(_study(tmp_path, MONTE_CARLO.format(seed=7)))
    from piezo_bench.bench.study import expand

    cells = expand(study)
    assert len(cells) == study.cells == 2 * 3
    assert [c.values['speed_kmh'] for c in cells] == [40.0] * 3 + [60.0] * 3
    # every grid cell sees the same draws; the draws differ from each other
    first, second = cells[:3], cells[3:]
    assert [c.values['load_kohm'] for c in first] == [c.values['load_kohm'] for c in second]
    assert len({c.values['load_kohm'] for c in first}) == 3
    assert all(30.0 <= c.config.load_kohm <= 80.0 for c in cells)
    assert cells[0].config.stack is not None
    assert cells[0].config.stack.coupling_n_per_v == cells[0].values['stack.coupling_n_per_v']
    assert len({c.key for c in cells}) == len(cells)
    # the same seed, the same draws and keys; another seed, other draws
    again = expand(load_study(_study(tmp_path, MONTE_CARLO.format(seed=7), 'again.yaml')))
    other = expand(load_study(_study(tmp_path, MONTE_CARLO.format(seed=8), 'other.yaml')))
    assert [c.key for c in again] == [c.key for c in cells]
    assert [c.values for c in again] == [c.values for c in cells]
    assert all(a.values['load_kohm'] != b.values['load_kohm'] for a, b in zip(cells, other, strict=True))


def test_an_axis_draws_the_same_whatever_other_axes_the_study_has(tmp_path: Path) -> None:
    from piezo_bench.bench.study import expand

    both = expand(load_study(_study(tmp_path, MONTE_CARLO.format(seed=7))))
    alone = MONTE_CARLO.format(seed=7).replace(
        '        load_kohm: {distribution: uniform, low: 30.0, high: 80.0}\n', ''
    )
    one = expand(load_study(_study(tmp_path, alone, 'alone.yaml')))
    name = 'stack.coupling_n_per_v'
    assert [c.values[name] for c in one] == [c.values[name] for c in both]


@pytest.mark.parametrize(
    ('text', 'expected'),
    [
        ('grid: {road_clas: [A]}', "grid axis 'road_clas' is not a run option (did you mean road_class?)"),
        ('grid: {road_class: [A, Z]}', "cell road_class='Z': road_class must be one of"),
        ('grid: {speed_kmh: [50, -3]}', 'cell speed_kmh=-3.0: speed_kmh must be > 0'),
        ('grid: {seed: [1.5]}', 'grid seed = 1.5: not an integer'),
        ('grid: {frame_size: [100, 100]}', 'grid axis frame_size lists a value twice'),
        ('fixed: {circuit: sshi}', "study.yaml: fixed: unknown circuit 'sshi'"),
        ('fixed: {load_kohm: 10}\ngrid: {load_kohm: [20]}', 'load_kohm is both a fixed setting and a grid axis'),
        ('grids: {seed: [1]}', "unknown study key 'grids' (did you mean grid?)"),
        ('scenario: car', 'scenario must be road or utm'),
        (
            'outputs: [measured.P_el_W]',
            "output 'measured.P_el_W' is not a report figure (did you mean measured.P_ele_W?)",
        ),
        (
            'random: {samples: 2, axes: {load_kohm: {distribution: gauss, mean: 1, std: 1}}}',
            'distribution must be one of normal, uniform, log-normal',
        ),
        ('random: {samples: 2, axes: {load_kohm: {distribution: normal, mean: 1}}}', 'needs mean and std'),
        ('random: {samples: 2, axes: {road_class: {distribution: normal, mean: 1, std: 1}}}', 'not a number option'),
        (
            'random: {samples: 40, axes: {stack.capacitance_f: {distribution: normal, mean: 3.2e-6, std: 3e-6}}}',
            'capacitance_f must be > 0',
        ),
        ('grid: {stack_params: [missing.yaml]}', 'missing.yaml: cannot read'),
        (
            'seed: -1\nrandom: {samples: 2, axes: {gamma: {distribution: uniform, low: 0.1, high: 0.5}}}',
            'seed must be >= 0',
        ),
        ('fixed: {profile: nowhere.csv, duration_s: 1.0}', 'nowhere.csv: cannot read it'),
        ('grid: {sample_rate_hz: [0.0]}', 'sample_rate_hz must be > 0'),
    ],
)
def test_a_bad_study_is_one_line_naming_the_problem_before_any_run(tmp_path: Path, text: str, expected: str) -> None:
    from piezo_bench.bench.study import expand

    path = _study(tmp_path, f'scenario: road\nfixed: {{duration_s: 1.0}}\n{text}\n' if 'scenario' not in text else text)
    with pytest.raises((ParameterError, InputFileError)) as error:
        expand(load_study(path))
    assert expected in str(error.value)
    assert '\n' not in str(error.value)


def test_the_example_study_and_the_paper_are_valid_studies() -> None:
    from piezo_bench.bench.paper import study_file
    from piezo_bench.bench.study import expand
    from piezo_bench.share import share_file

    example = load_study(share_file('config', 'study_example.yaml'))
    assert len(expand(example)) == example.cells == 3 * 3 * 2 * 2 * 3
    paper = load_study(study_file(quick=False))
    assert [p.name for p in paper.parts] == ['step', 'sine', 'road']
    assert len(expand(paper)) == 9 + 25 + 25


def test_study_outputs_are_the_report_figures_a_run_has() -> None:
    """FIGURES names exactly what a run's report can hold, a circuit's too."""
    from piezo_bench.bench.scenario import RunConfig, run_inprocess
    from piezo_bench.bench.study import report_figures

    names: set[str] = set()
    for config in (
        RunConfig(scenario='utm', duration_s=1.0),
        RunConfig(scenario='road', duration_s=1.0, circuit='sece', sensor_node=True),
    ):
        names |= set(report_figures(run_inprocess(config)[1]))
    assert names == set(FIGURES)


def test_batches_are_cheap_at_first_and_single_cells_at_the_end() -> None:
    cells = list(range(200))
    sizes = [len(b) for b in batches_of(cells, 2)]  # type: ignore[arg-type]
    assert sum(sizes) == 200
    assert sizes[0] == 16
    assert sizes == sorted(sizes, reverse=True)
    assert sizes[-4:] == [1, 1, 1, 1]
    assert [b[0] for b in batches_of(cells, 2)][:2] == [0, 16]  # type: ignore[arg-type]
    assert [len(b) for b in batches_of(cells[:7], 2, batch_size=3)] == [3, 3, 1]  # type: ignore[arg-type]
    assert len(batches_of(list(range(10**6)), 2)) < 10**6 / 15  # type: ignore[arg-type]


# --- sweeps on a real cluster --------------------------------------------------------------


def test_a_40_cell_study_on_a_scheduler_and_two_workers(tmp_path: Path, cluster: DaskCluster) -> None:
    study = _study(tmp_path, GRID_40)
    out = tmp_path / 'rows'
    result = _sweep(str(study), '--out', str(out), '--scheduler', cluster.address)
    assert result.returncode == 0, result.stderr
    assert '40 computed now' in result.stdout
    assert 'piezo-bench: sweep 40/40 cells, ' in result.stderr  # the progress, a line per tenth off a terminal
    rows = ResultStore(out).read().to_pylist()
    assert len(rows) == 40
    assert pq.read_table(out).num_rows == 40  # one schema in every file: any reader of the folder
    assert len({r['cell_key'] for r in rows}) == 40
    assert len({r['worker'] for r in rows}) == 2  # both workers ran cells

    # two random cells equal `piezo-bench run ... --engine inprocess --report-json` bit for bit
    for row in random.Random(14).sample(rows, 2):
        report_path = tmp_path / f'cell{row["cell_index"]}.json'
        command = [*CLI, 'run', 'road', '--engine', 'inprocess', '--duration-s', '2.0']
        command += ['--road-class', row['road_class'], '--speed-kmh', repr(row['speed_kmh'])]
        command += ['--load-kohm', repr(row['load_kohm']), '--report-json', str(report_path)]
        run = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
        assert run.returncode == 0, run.stderr
        report = json.loads(report_path.read_text())
        expected = {
            f'{section}.{name}': value
            for section in ('ideal', 'measured', 'energy_balance')
            for name, value in report[section].items()
        }
        expected.update({f'circuit.{k}': v for k, v in report['circuit'].items() if not isinstance(v, (dict, str))})
        expected.update({f'circuit.energy_balance.{k}': v for k, v in report['circuit']['energy_balance'].items()})
        got = {k: v for k, v in _figures(row).items() if v is not None}
        assert got == expected

    again = _sweep(str(study), '--out', str(out), '--scheduler', cluster.address, '--resume')
    assert again.returncode == 0, again.stderr
    assert '40 stored before, 0 computed now: nothing left to run' in again.stdout
    assert len(ResultStore(out).read()) == 40

    summary = _sweep('--summary', str(out))
    assert summary.returncode == 0, summary.stderr
    assert 'grouped by road_class, speed_kmh, load_kohm' in summary.stdout
    assert summary.stdout.count('measured.P_ele_W') == 1
    assert pq.read_table(out).num_rows == 40  # the plots do not stand in the dataset's way
    plots = sorted(p.name for p in (out / '_summary').glob('*.png'))
    assert plots == [
        'main_distribution_load_kohm.png',
        'main_distribution_road_class.png',
        'main_distribution_speed_kmh.png',
        'main_heatmap_road_class_speed_kmh.png',
    ]


def _start_sweep(tmp_path: Path, cells: int, duration_s: float, out: Path, *args: str) -> subprocess.Popen[str]:
    """``sweep`` of ``cells`` roads (a seed each), one cell per task, in the background."""
    seeds = ', '.join(str(s) for s in range(1, cells + 1))
    study = _study(tmp_path, f'scenario: road\nfixed: {{duration_s: {duration_s}}}\ngrid: {{seed: [{seeds}]}}\n')
    command = [*CLI, 'sweep', str(study), '--out', str(out), '--batch-size', '1', *args]
    # a session of its own, as a shell job: a Ctrl-C goes to its whole process group
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_parts(out: Path, n: int, driver: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 120
    while len(list(out.glob('part-*.parquet'))) < n:
        assert driver.poll() is None, driver.communicate()
        assert time.monotonic() < deadline, 'no cell finished'
        time.sleep(0.01)


def test_a_worker_killed_mid_study_loses_no_cell_and_stores_none_twice(tmp_path: Path, cluster: DaskCluster) -> None:
    out = tmp_path / 'rows'
    driver = _start_sweep(tmp_path, 40, 30.0, out, '--scheduler', cluster.address)
    try:
        _wait_for_parts(out, 3, driver)
        victim = cluster.workers[0]
        victim.send_signal(signal.SIGKILL)
        stored_at_kill = len(list(out.glob('part-*.parquet')))
        stdout, stderr = driver.communicate(timeout=240)
    finally:
        _stop([driver])  # type: ignore[list-item]
    assert victim.wait(timeout=10) == -signal.SIGKILL
    assert stored_at_kill < 40, 'the study ended before the worker was killed'
    assert driver.returncode == 0, stderr
    rows = ResultStore(out).read().to_pylist()
    assert sorted(r['cell_index'] for r in rows) == list(range(40))
    assert len({r['cell_key'] for r in rows}) == 40
    assert '40 computed now' in stdout


def test_monte_carlo_rows_follow_the_study_seed(tmp_path: Path, cluster: DaskCluster) -> None:
    tables = {}
    for name, seed in (('first', 7), ('again', 7), ('other', 8)):
        study = _study(tmp_path, MONTE_CARLO.format(seed=seed), f'{name}.yaml')
        result = _sweep(str(study), '--out', str(tmp_path / name), '--scheduler', cluster.address)
        assert result.returncode == 0, result.stderr
        rows = ResultStore(tmp_path / name).read().to_pylist()
        tables[name] = [(r['cell_key'], r['load_kohm'], r['stack.coupling_n_per_v'], _figures(r)) for r in rows]
    assert len(tables['first']) == 6
    assert tables['again'] == tables['first']
    assert all(a[1] != b[1] and a[3] != b[3] for a, b in zip(tables['first'], tables['other'], strict=True))


def test_ctrl_c_keeps_the_finished_rows_and_leaves_no_worker(tmp_path: Path) -> None:
    out = tmp_path / 'rows'
    driver = _start_sweep(tmp_path, 200, 60.0, out, '--workers', '2')
    try:
        _wait_for_parts(out, 2, driver)
        children = psutil.Process(driver.pid).children(recursive=True)
        assert len(children) >= 2  # the local cluster's processes
        os.killpg(driver.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the client and its cluster
        _, stderr = driver.communicate(timeout=60)
    finally:
        _stop([driver])  # type: ignore[list-item]
    assert driver.returncode == 130, stderr
    assert 'piezo-bench: interrupted' in stderr
    assert 'piezo-bench: stopping: storing the ' in stderr  # the cells in progress finished and were kept
    _, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, f'left running: {[p.pid for p in alive]}'
    parts = list(out.glob('part-*.parquet'))
    rows = ResultStore(out).read()
    assert 2 <= rows.num_rows == sum(pq.read_metadata(p).num_rows for p in parts) < 200
    assert not list(out.glob('.*.tmp'))


# --- the command's errors ------------------------------------------------------------------


def test_sweep_command_errors_are_one_line(tmp_path: Path) -> None:
    bad = _study(tmp_path, 'scenario: road\ngrid: {speed_kmhh: [1]}\n')
    cases = [
        ([str(bad), '--out', str(tmp_path / 'x')], "grid axis 'speed_kmhh' is not a run option"),
        ([str(tmp_path / 'none.yaml'), '--out', str(tmp_path / 'x')], 'cannot read the study'),
        ([str(bad)], 'sweep needs a STUDY file and --out DIR'),
        (['--summary', str(tmp_path)], 'cannot read the study description'),
        ([str(bad), '--out', 'x', '--scheduler', 'tcp://127.0.0.1:1', '--workers', '2'], '--workers sizes the local'),
        (['--summary', str(tmp_path), '--out', 'x'], 'give no STUDY and no --out'),
    ]
    for args, expected in cases:
        result = _sweep(*args, timeout=60)
        assert result.returncode == 2, (args, result.stderr)
        assert result.stderr.startswith('piezo-bench: error: '), result.stderr
        assert expected in result.stderr, result.stderr
        assert result.stderr.count('\n') == 1, result.stderr
    assert not (tmp_path / 'x').exists()


def test_rows_are_not_mixed_without_resume(tmp_path: Path) -> None:
    study = parse_study({'scenario': 'road', 'fixed': {'duration_s': 1.0}}, tmp_path)
    store = ResultStore(tmp_path / 'rows')
    store.prepare(study, resume=False)
    store.write([{'cell_key': 'k', 'cell_index': 0}])
    store.write([{'cell_key': 'k', 'cell_index': 0}])  # a batch run twice is stored once
    assert ResultStore(tmp_path / 'rows').read().num_rows == 1
    with pytest.raises(InputFileError, match='give --resume'):
        ResultStore(tmp_path / 'rows').prepare(study, resume=False)
    (tmp_path / 'rows' / 'part-bad.parquet').write_text('not parquet')
    with pytest.raises(InputFileError, match=r'part-bad\.parquet: not a readable Parquet file'):
        ResultStore(tmp_path / 'rows').read()


def test_cells_of_two_parts_or_two_draws_are_stored_apart_even_when_their_runs_agree(
    tmp_path: Path, cluster: DaskCluster
) -> None:
    """A part and a draw make a cell: the same configuration twice is two rows, never one or three."""
    study = _study(
        tmp_path,
        """
        parts:
          a: {scenario: road, fixed: {duration_s: 1.0}, grid: {speed_kmh: [30.0, 50.0]}}
          b: {scenario: road, fixed: {duration_s: 1.0}, grid: {speed_kmh: [50.0]},
              random: {samples: 3, axes: {load_kohm: {distribution: normal, mean: 51.43, std: 0.0}}}}
        """,
    )
    out = tmp_path / 'rows'
    result = _sweep(str(study), '--out', str(out), '--scheduler', cluster.address, '--batch-size', '5')
    assert result.returncode == 0, result.stderr
    rows = ResultStore(out).read().to_pylist()
    assert [(r['part'], r['speed_kmh'], r['sample']) for r in rows] == [
        ('a', 30.0, None),
        ('a', 50.0, None),
        ('b', 50.0, 0),
        ('b', 50.0, 1),
        ('b', 50.0, 2),
    ]
    assert len({r['cell_key'] for r in rows}) == 5
    assert len({r['measured.P_ele_W'] for r in rows[1:]}) == 1  # one run, four cells


def test_resume_goes_on_with_the_same_study_only(tmp_path: Path) -> None:
    first = parse_study({'name': 's', 'scenario': 'road', 'grid': {'seed': [1, 2]}}, tmp_path)
    grown = parse_study({'name': 's', 'scenario': 'road', 'grid': {'seed': [1, 2, 3]}}, tmp_path)
    other = parse_study({'name': 's', 'scenario': 'road', 'grid': {'speed_kmh': [40.0]}}, tmp_path)
    store = ResultStore(tmp_path / 'rows')
    store.prepare(first, resume=False)
    store.write([{'cell_key': 'k', 'cell_index': 0}])
    ResultStore(tmp_path / 'rows').prepare(grown, resume=True)  # the grid may grow
    with pytest.raises(InputFileError, match='holds the rows of another study'):
        ResultStore(tmp_path / 'rows').prepare(other, resume=True)
    longer = parse_study(
        {'name': 's', 'scenario': 'road', 'fixed': {'duration_s': 30.0}, 'grid': {'seed': [1, 2]}}, tmp_path
    )
    with pytest.raises(InputFileError, match='other fixed settings'):
        ResultStore(tmp_path / 'rows').prepare(longer, resume=True)
    profile = tmp_path / 'road.csv'
    profile.write_text('time_s,road_height_m\n0,0\n1,0.001\n')
    with_file = {'name': 'f', 'scenario': 'road', 'fixed': {'road_profile': 'road.csv'}, 'grid': {'seed': [1]}}
    store = ResultStore(tmp_path / 'rows_f')
    store.prepare(parse_study(with_file, tmp_path), resume=False)
    store.write([{'cell_key': 'k', 'cell_index': 0}])
    profile.write_text('time_s,road_height_m\n0,0\n1,0.002\n')  # the same name, another road
    with pytest.raises(InputFileError, match='or files'):
        ResultStore(tmp_path / 'rows_f').prepare(parse_study(with_file, tmp_path), resume=True)


def test_a_sweep_that_cannot_start_leaves_no_folder_and_one_line(tmp_path: Path) -> None:
    study = _study(tmp_path, 'scenario: road\nfixed: {duration_s: 1.0}\n')
    for address, expected in (('127.0.0.1:8799x', 'cannot reach the Dask scheduler at 127.0.0.1:8799x'),):
        result = _sweep(str(study), '--out', str(tmp_path / 'rows'), '--scheduler', address, timeout=60)
        assert result.returncode == 2, result.stderr
        assert result.stderr.startswith('piezo-bench: error: '), result.stderr
        assert expected in result.stderr
        assert result.stderr.count('\n') == 1, result.stderr
    assert not (tmp_path / 'rows').exists()
