"""`piezo-bench sweep STUDY --out DIR`: a study's cells on a Dask cluster, into a Parquet dataset.

Each cell is `run_inprocess` of its `RunConfig`, the function ``run --engine inprocess``
calls, so a row equals that command's report bit for bit. The cells go to the workers in
batches (a task of a few cells costs the scheduler ~2 ms, a 60 s road ~55 ms to run). A
worker is one process for the whole study: it imports the engines and loads their compiled
kernels once, when the sweep starts, and keeps them warm for every cell after.

The client writes each finished batch as one Parquet file under ``DIR`` (written aside and
renamed, so a file is whole or absent): a study stopped by Ctrl-C, a lost worker or a crash
keeps every batch that finished. A batch whose worker dies is run again elsewhere by Dask;
a row is stored once, by its cell key (`study.Cell.key`), which ``--resume`` skips.

Dask, distributed and pyarrow are imported here only, when a sweep runs.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__
from ..core.errors import ParameterError
from ..csvio import InputFileError
from ..jsonio import json_safe
from .study import (
    FIGURES,
    INTEGER_FIGURES,
    Cell,
    Study,
    cell_inputs,
    expand,
    identity_of,
    input_columns,
    report_figures,
)

if TYPE_CHECKING:
    import pyarrow as pa
    from distributed import Client

__all__ = ['ResultStore', 'SweepError', 'SweepOutcome', 'batches_of', 'row_schema', 'run_cells', 'run_sweep']

STUDY_FILE = '_study.json'  # a leading _: Parquet readers of the folder skip it
MAX_BATCH = 16


class SweepError(RuntimeError):
    """The cluster could not finish the study; the message says why. Stored rows stay."""


@dataclass
class SweepOutcome:
    """What a sweep did: cells in the study, found stored, computed now, failed; its time."""

    cells: int
    stored_before: int
    computed: int
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0  # the whole sweep, the cluster's start-up included
    work_s: float = 0.0  # from the first task's submission to the last row stored
    workers: int = 0
    batch_size: int = 0  # the largest batch (batches shrink towards the end)


class ResultStore:
    """A study's Parquet dataset: one file per finished batch, every row keyed by its cell."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self._keys: set[str] | None = None

    def prepare(self, study: Study, resume: bool) -> None:
        """Make the folder; refuse to mix a new study into stored rows unless resuming."""
        if self.out.exists() and not self.out.is_dir():
            msg = f'{self.out}: exists and is not a folder'
            raise InputFileError(msg)
        if self.parts() and not resume:
            msg = f'{self.out}: holds the rows of a study already; give --resume to go on with it, or a new --out'
            raise InputFileError(msg)
        description = {**study.describe(with_files=True), 'version': __version__}
        if self.parts() and (self.out / STUDY_FILE).exists():
            stored = self.study()
            version = stored.get('version')
            if version != __version__:
                msg = (
                    f'{self.out}: its rows were made by piezo_bench {version}, this is {__version__}: '
                    'their results may differ; give a new --out'
                )
                raise InputFileError(msg)
            if identity_of(stored) != identity_of(description):
                msg = (
                    f'{self.out}: holds the rows of another study ({stored.get("name")!r}, or other fixed '
                    'settings, axes, draws, outputs or files); --resume goes on with the same study (its grid '
                    'may grow): give a new --out'
                )
                raise InputFileError(msg)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            self._atomic_write(self.out / STUDY_FILE, json.dumps(json_safe(description), indent=2).encode())
        except OSError as exc:
            msg = f'{self.out}: cannot write the study folder ({exc.strerror or exc})'
            raise InputFileError(msg) from None

    def parts(self) -> list[Path]:
        return sorted(self.out.glob('part-*.parquet')) if self.out.is_dir() else []

    def keys(self) -> set[str]:
        """The cell keys stored (read once, then kept up to date by `write`)."""
        if self._keys is None:
            import pyarrow.parquet as pq

            self._keys = set()
            for path in self.parts():
                self._keys.update(pq.read_table(path, columns=['cell_key']).column('cell_key').to_pylist())
        return self._keys

    def write(self, rows: Sequence[dict[str, Any]], outputs: tuple[str, ...] | None = None) -> int:
        """Store the rows of cells not stored yet (a batch run twice is stored once); how many."""
        import pyarrow.parquet as pq

        keys = self.keys()
        fresh = list({row['cell_key']: row for row in rows if row['cell_key'] not in keys}.values())
        if not fresh:
            return 0
        path = self.out / f'part-{time.strftime("%Y%m%dT%H%M%S")}-{uuid.uuid4().hex[:12]}.parquet'
        temporary = path.with_name('.' + path.name + '.tmp')
        with _interrupt_deferred():  # a Ctrl-C now stops the sweep after this batch is stored
            pq.write_table(_table(fresh, outputs), temporary)
            os.replace(temporary, path)
            keys.update(row['cell_key'] for row in fresh)  # before the deferred interrupt is raised
        return len(fresh)

    def read(self) -> pa.Table:
        """Every stored row as one table (columns one batch lacks are null there)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = self.parts()
        if not parts:
            msg = f'{self.out}: holds no study rows (no part-*.parquet)'
            raise InputFileError(msg)
        tables = []
        for path in parts:
            try:
                tables.append(pq.read_table(path))
            except (OSError, pa.ArrowException) as exc:
                msg = f'{path}: not a readable Parquet file ({exc})'
                raise InputFileError(msg) from None
        return pa.concat_tables(tables, promote_options='permissive').sort_by('cell_index')

    def study(self) -> dict[str, Any]:
        path = self.out / STUDY_FILE
        try:
            return json.loads(path.read_text(encoding='utf-8'))  # type: ignore[no-any-return]
        except OSError as exc:
            msg = f'{path}: cannot read the study description ({exc.strerror or exc}); is {self.out} a sweep folder?'
            raise InputFileError(msg) from None
        except json.JSONDecodeError as exc:
            msg = f'{path}: not JSON ({exc})'
            raise InputFileError(msg) from None

    @staticmethod
    def _atomic_write(path: Path, data: bytes) -> None:
        temporary = path.with_name('.' + path.name + '.tmp')
        temporary.write_bytes(data)
        os.replace(temporary, path)


@contextmanager
def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _interrupt_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs; raise KeyboardInterrupt after it if one
    came (the CLI's stop), so that no file is left half written. Main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, lambda signum, _frame: caught.append(signum)) for sig in stops}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if caught:
        raise KeyboardInterrupt


def row_schema(outputs: tuple[str, ...] | None = None) -> pa.Schema:
    """The columns of every row of a study, in one schema: every file of the folder has it,
    so any Parquet reader of the folder (pyarrow, pandas, Dask) sees one table."""
    import pyarrow as pa

    arrow = {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string(), list: pa.list_(pa.float64())}
    fields = [('cell_key', pa.string()), ('cell_index', pa.int64()), ('part', pa.string()), ('sample', pa.int64())]
    fields += [(name, arrow[kind]) for name, kind in input_columns().items()]
    fields += [(name, pa.int64() if name in INTEGER_FIGURES else pa.float64()) for name in outputs or FIGURES]
    fields += [('cell_wall_time_s', pa.float64()), ('engine_wall_time_s', pa.float64())]
    fields += [('worker', pa.string()), ('version', pa.string())]
    return pa.schema(fields)


def _table(rows: Sequence[dict[str, Any]], outputs: tuple[str, ...] | None) -> pa.Table:
    import pyarrow as pa

    schema = row_schema(outputs)
    return pa.Table.from_pylist([{name: row.get(name) for name in schema.names} for row in rows], schema=schema)


def run_cells(cells: Sequence[Cell], outputs: tuple[str, ...] | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """Run ``cells`` here, one after another: their rows, and a line for each cell that failed.

    This is the task a worker runs for a batch; a cell's row is every input of its run, the
    report's figures (``outputs`` only, if given), the seed, its wall time and the worker.
    """
    from .scenario import run_inprocess

    worker = _worker_name()
    rows, failures = [], []
    for cell in cells:
        started = time.perf_counter()
        try:
            _, report = run_inprocess(cell.config, keep_signals=False)
        except Exception as exc:  # a model's refusal (ParameterError), a bug: this cell fails, not the study
            failures.append(f'cell {cell.index} ({_values_text(cell)}): {type(exc).__name__}: {exc}')
            continue
        row: dict[str, Any] = {
            'cell_key': cell.key,
            'cell_index': cell.index,
            'part': cell.part,
            'sample': cell.sample,
            **cell_inputs(cell.config),
            **cell.values,  # the axes as the study wrote them (a file axis: its path there)
            **report_figures(report, outputs),
            'engine_wall_time_s': report['engine_wall_time_s'],
            'worker': worker,
            'version': __version__,
        }
        row = json_safe(row)
        row['cell_wall_time_s'] = time.perf_counter() - started  # the worker's whole time on the cell
        rows.append(row)
    return rows, failures


def _load_kernels() -> None:
    """Import the engines and load their compiled kernels (compiled at install, or numba's cache)."""
    from ..core.stepping import compile_kernels

    compile_kernels()


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f'local-{os.getpid()}'


def _values_text(cell: Cell) -> str:
    return ', '.join(f'{k}={v!r}' for k, v in cell.values.items()) or 'fixed settings'


def batches_of(cells: Sequence[Cell], workers: int, batch_size: int | None = None) -> list[list[Cell]]:
    """The tasks of a sweep: ``batch_size`` cells each if given, else guided: each batch a
    quarter of what is left per worker, at most `MAX_BATCH` cells (a task costs the
    scheduler ~2 ms, and a batch is what a lost worker reruns), shrinking to single cells
    at the end, so that no worker is left with a long batch while the others idle."""
    out: list[list[Cell]] = []
    i = 0
    while i < len(cells):
        size = batch_size or max(1, min(MAX_BATCH, math.ceil((len(cells) - i) / (4 * max(1, workers)))))
        out.append(list(cells[i : i + size]))
        i += size
    return out


# Dask's nannies start workers with MALLOC_TRIM_THRESHOLD_=65536. Setting it turns off
# glibc's adaptive mmap threshold, so every large array of a run is a fresh mmap whose pages
# fault in again: a 60 s road ran at 69 ms instead of 53 ms. The local cluster unsets it.
_TRIM = 'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_'


@contextmanager
def _client(scheduler: str | None, workers: int | None) -> Iterator[Client]:
    """A client of the cluster at ``scheduler``, or of a local one (a process per core)."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout='10s')
        except (OSError, TimeoutError, ValueError, TypeError) as exc:  # down, or not an address
            msg = f'cannot reach the Dask scheduler at {scheduler} ({exc})'
            raise ParameterError(msg) from None
        with client:
            yield client
        return
    import dask

    n = workers or os.cpu_count() or 1
    # The local cluster's processes ignore SIGINT: a terminal's Ctrl-C goes to the whole
    # process group, and workers that died of it would leave the batches in progress
    # unfinished; the client stops them itself (an ignored signal stays ignored in a child).
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
    try:
        with dask.config.set({_TRIM: None}):  # see MALLOC_TRIM above
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host='127.0.0.1',
                dashboard_address=None,
                silence_logs=logging.CRITICAL,  # a cell's error is the study's to report
            )
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


Progress = Callable[[int, int, float], None]


def run_sweep(
    study: Study,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    batch_size: int | None = None,
    progress: Progress | None = None,
    notice: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every cell of ``study`` not stored in ``out`` yet, on Dask; store rows as batches finish.

    A KeyboardInterrupt (Ctrl-C) stops it gracefully: no new batch starts, the batches in
    progress finish and are stored (``notice`` says so), then it is raised again; a second
    one drops them. ``progress(done, total, seconds)`` follows the cells.
    """
    if workers is not None and workers < 1:
        msg = f'--workers must be >= 1, got {workers}'
        raise ParameterError(msg)
    if batch_size is not None and batch_size < 1:
        msg = f'--batch-size must be >= 1, got {batch_size}'
        raise ParameterError(msg)
    cells = expand(study)  # every cell checked before anything starts
    store = ResultStore(out)
    new_folder = not store.out.exists()
    store.prepare(study, resume)
    stored = store.keys()
    todo = [cell for cell in cells if cell.key not in stored]
    outcome = SweepOutcome(cells=len(cells), stored_before=len(cells) - len(todo), computed=0)
    if not todo:
        return outcome
    try:
        _run_on_cluster(study, todo, store, outcome, scheduler, workers, batch_size, progress, notice)
    except BaseException:
        if new_folder and not store.parts():  # nothing ran: leave no folder behind
            (store.out / STUDY_FILE).unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                store.out.rmdir()
        raise
    return outcome


def _run_on_cluster(
    study: Study,
    todo: list[Cell],
    store: ResultStore,
    outcome: SweepOutcome,
    scheduler: str | None,
    workers: int | None,
    batch_size: int | None,
    progress: Progress | None,
    notice: Callable[[str], None] | None,
) -> None:
    started = time.perf_counter()
    with _client(scheduler, workers) as client:
        from distributed import as_completed

        outcome.workers = len(client.scheduler_info(n_workers=-1)['workers'])
        if outcome.workers == 0:
            msg = f'the Dask scheduler at {scheduler} has no workers'
            raise ParameterError(msg)
        try:
            client.run(_load_kernels)  # on every worker at once, before the first cell
        except Exception as exc:  # a worker without the package, or with another version of it
            msg = f'the Dask workers cannot load the bench: {type(exc).__name__}: {exc}'
            raise SweepError(msg) from None
        batches = batches_of(todo, outcome.workers, batch_size)
        outcome.batch_size = max(len(batch) for batch in batches)
        futures = [client.submit(run_cells, batch, study.outputs, pure=False) for batch in batches]
        ready = time.perf_counter()  # the rate the progress shows: of the cluster at work

        stored: set[str] = set()

        def store_batch(future: Any) -> None:
            stored.add(future.key)  # first: an interrupt raised at the end of the write stores it once
            try:
                rows, failures = future.result()
            except Exception as exc:  # a worker lost too often (KilledWorker), an engine crash
                msg = f'a batch of cells failed on the cluster: {type(exc).__name__}: {exc}'
                raise SweepError(msg) from None
            outcome.computed += store.write(rows, study.outputs)
            outcome.failed += failures
            if progress is not None:
                progress(outcome.computed + len(outcome.failed), len(todo), time.perf_counter() - ready)

        def store_finished() -> None:
            """Store every batch that has finished and is not stored yet (before the sweep ends on an error)."""
            for future in futures:
                if future.key not in stored and future.status == 'finished':
                    store_batch(future)

        try:
            try:
                for future in as_completed(futures):
                    store_batch(future)
            except SweepError:
                store_finished()  # what finished elsewhere stays
                raise
            except KeyboardInterrupt:
                # the first Ctrl-C: start nothing new, store what is running or finished
                running = {key for keys in client.processing().values() for key in keys}
                left = [f for f in futures if f.key not in stored and (f.key in running or f.status == 'finished')]
                client.cancel([f for f in futures if f.key not in stored and f not in left])
                if notice is not None and left:
                    notice(f'stopping: storing the {len(left)} batches in progress (Ctrl-C again to drop them)')
                for future in as_completed(left):
                    if future.status == 'finished' and future.key not in stored:
                        store_batch(future)
                raise
        finally:
            client.cancel(futures)  # nothing more runs; what finished is stored
    outcome.wall_s = time.perf_counter() - started
    outcome.work_s = time.perf_counter() - ready
