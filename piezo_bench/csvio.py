"""CSV profiles in and wide tables out, with one-line errors that name the file."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ['InputFileError', 'read_columns', 'refuse_existing', 'write_columns']

FloatArray = NDArray[np.float64]


class InputFileError(ValueError):
    """A file given by the user is missing or malformed; the message names file and problem."""


def read_columns(path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict[str, FloatArray]:
    """Read the named numeric columns of a CSV file with a header row.

    ``required`` must all be present; of ``optional``, those present are returned.
    """
    file = Path(path)
    if not file.is_file():
        msg = f'{file}: no such file'
        raise InputFileError(msg)
    try:
        with file.open(newline='', encoding='utf-8') as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        msg = f'{file}: cannot be read as CSV ({exc})'
        raise InputFileError(msg) from exc
    rows = [row for row in rows if row and any(cell.strip() for cell in row)]
    if not rows:
        msg = f'{file}: empty, expected a header row with {", ".join(required)}'
        raise InputFileError(msg)
    header = [cell.strip() for cell in rows[0]]
    missing = [name for name in required if name not in header]
    if missing:
        msg = f'{file}: missing column(s) {", ".join(missing)} (header has {", ".join(header)})'
        raise InputFileError(msg)
    wanted = list(required) + [name for name in optional if name in header]
    index = {name: header.index(name) for name in wanted}
    data: dict[str, list[float]] = {name: [] for name in wanted}
    for line_no, row in enumerate(rows[1:], start=2):
        for name, col in index.items():
            try:
                value = float(row[col])
            except (IndexError, ValueError):
                cell = row[col] if col < len(row) else ''
                msg = f'{file}: line {line_no}: column {name} is not a number ({cell!r})'
                raise InputFileError(msg) from None
            if not math.isfinite(value):
                msg = f'{file}: line {line_no}: column {name} is not finite ({value})'
                raise InputFileError(msg)
            data[name].append(value)
    if len(rows) < 3:
        msg = f'{file}: needs at least two data rows, has {len(rows) - 1}'
        raise InputFileError(msg)
    return {name: np.asarray(values, dtype=np.float64) for name, values in data.items()}


def refuse_existing(path: str | Path) -> None:
    """An output file the user named must not exist yet: `InputFileError` if it does."""
    if Path(path).exists():
        msg = f'{path}: exists already; not overwriting it'
        raise InputFileError(msg)


def write_columns(path: str | Path, columns: dict[str, FloatArray]) -> None:
    """Write equal-length columns as a new CSV table with a header row.

    An existing file is never overwritten (`InputFileError`), and the table appears whole or
    not at all: it is written beside its name and renamed when complete.
    """
    names = list(columns)
    arrays = [np.asarray(columns[name], dtype=np.float64) for name in names]
    lengths = {a.size for a in arrays}
    if len(lengths) > 1:
        msg = f'columns of unequal length: {dict(zip(names, (a.size for a in arrays), strict=True))}'
        raise ValueError(msg)
    file = Path(path)
    refuse_existing(file)
    partial = file.with_name(f'.{file.name}.partial')
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        handle = partial.open('w', newline='', encoding='utf-8')
    except OSError as exc:
        msg = f'{file}: cannot write the CSV file ({exc.strerror or exc})'
        raise InputFileError(msg) from None
    try:
        try:
            with handle:
                writer = csv.writer(handle)
                writer.writerow(names)
                for row in zip(*arrays, strict=True):
                    writer.writerow([repr(float(v)) for v in row])
        except OSError as exc:  # the disk filled, say
            msg = f'{file}: cannot write the CSV file ({exc.strerror or exc})'
            raise InputFileError(msg) from None
        refuse_existing(file)  # it may have appeared while this one was written
        partial.rename(file)
    finally:
        partial.unlink(missing_ok=True)
