"""`piezo-bench sweep --summary DIR`: a stored study's figures grouped by its grid axes.

Each group is one combination of a part's grid values; its statistics run over what the
group spans: the road seeds (``seed`` is a grid axis the summary aggregates, not groups by)
and the Monte Carlo draws. Plots: a heat map of a figure's group mean over two grid axes,
and, per grid axis, the figure's distribution at each of the axis's values. Rows of grid
values the study no longer lists (a resumed study whose grid changed) are left out, and
counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ParameterError
from ..csvio import InputFileError
from .sweep import ResultStore

__all__ = ['DEFAULT_FIGURES', 'SUMMARY_FOLDER', 'GroupStats', 'group_stats', 'summarize']

DEFAULT_FIGURES = ('ideal.P_ele_W', 'measured.P_ele_W', 'measured.eta_NP')
CIRCUIT_DEFAULT_FIGURES = ('circuit.P_into_storage_W', 'circuit.P_dc_load_W')
AGGREGATED_AXES = ('seed',)  # a road's seed is a sample of the road, like a draw
QUANTILES = (0.05, 0.5, 0.95)
SUMMARY_FOLDER = '_summary'  # a leading _: readers of the Parquet folder skip it

GroupStats = dict[str, Any]


def group_stats(
    rows: dict[str, list[Any]], part: str, axes: Sequence[str], figure: str
) -> list[tuple[tuple[Any, ...], GroupStats]]:
    """(grid values, statistics of ``figure``) for each group of ``part``, in the grid's order."""
    groups: dict[tuple[Any, ...], list[float]] = {}
    for i, name in enumerate(rows['part']):
        if name != part:
            continue
        key = tuple(rows[axis][i] for axis in axes)
        value = rows[figure][i] if figure in rows else None
        groups.setdefault(key, [])
        if value is not None and math.isfinite(value):
            groups[key].append(float(value))
    out = []
    for key, values in groups.items():
        data = np.asarray(values)
        stats: GroupStats = {'n': data.size}
        if data.size:
            stats['mean'] = float(data.mean())
            stats['std'] = float(data.std(ddof=1)) if data.size > 1 else 0.0
            for q, value in zip(QUANTILES, np.quantile(data, QUANTILES), strict=True):
                stats[f'q{round(100 * q):02d}'] = float(value)
        out.append((key, stats))
    return out


def summarize(
    out: Path, figures: Sequence[str] | None = None, heatmap: Sequence[str] | None = None, plots: bool = True
) -> tuple[str, list[Path]]:
    """The summary tables of the study stored in ``out``, and the plots written to ``out/_summary``."""
    store = ResultStore(out)
    study = store.study()
    table = store.read()
    rows, outside = _in_grid(table.to_pydict(), study['parts'])
    names = list(figures) if figures else [f for f in (study.get('outputs') or _defaults(rows)) if _has(rows, f)]
    for name in names:
        if name not in rows:
            msg = f'{out}: the rows hold no figure {name!r} (they hold {", ".join(_figure_columns(rows))})'
            raise ParameterError(msg)
    lines = [f'study {study["name"]}: {table.num_rows - outside} rows in {out}']
    if outside:
        lines[0] += f' ({outside} more of grid values the study no longer lists, left out)'
    files: list[Path] = []
    for part in study['parts']:
        axes = [a for a, values in part['grid'].items() if a not in AGGREGATED_AXES]
        spanned = [a for a in AGGREGATED_AXES if a in part['grid']]
        if part['random']:
            spanned.append(f'{part["samples"]} draws of {", ".join(a["name"] for a in part["random"])}')
        over = f'over {" and ".join(spanned)}' if spanned else 'one run per group'
        lines += ['', f'part {part["name"]} ({part["scenario"]}): grouped by {", ".join(axes) or "nothing"}, {over}']
        for name in names:
            lines += _table(rows, part['name'], axes, name)
        if plots:
            files += _plots(rows, part, axes, names[0] if names else None, heatmap, out / SUMMARY_FOLDER)
    return '\n'.join(lines), files


def _in_grid(rows: dict[str, list[Any]], parts: list[dict[str, Any]]) -> tuple[dict[str, list[Any]], int]:
    """The rows whose part and grid values the study lists, and how many others there were."""
    grids = {part['name']: part['grid'] for part in parts}
    keep = [
        i
        for i, name in enumerate(rows['part'])
        if name in grids and all(rows[axis][i] in values for axis, values in grids[name].items())
    ]
    total = len(rows['part'])
    return {column: [values[i] for i in keep] for column, values in rows.items()}, total - len(keep)


def _defaults(rows: dict[str, list[Any]]) -> tuple[str, ...]:
    """The default figures: the paper's powers and efficiency, and a circuit's, when one ran."""
    circuits = any(c not in (None, 'resistive') for c in rows.get('circuit', []))
    return DEFAULT_FIGURES + (CIRCUIT_DEFAULT_FIGURES if circuits else ())


def _has(rows: dict[str, list[Any]], figure: str) -> bool:
    return figure in rows and any(v is not None for v in rows[figure])


def _figure_columns(rows: dict[str, list[Any]]) -> list[str]:
    return [c for c in rows if c.split('.')[0] in ('ideal', 'measured', 'energy_balance', 'circuit')]


def _table(rows: dict[str, list[Any]], part: str, axes: Sequence[str], figure: str) -> list[str]:
    width = max([len(a) for a in axes] + [8])
    head = ' '.join(f'{a:>{width}}' for a in axes)
    lines = [f'  {figure}', f'  {head} {"n":>4} {"mean":>11} {"std":>11} {"q05":>11} {"q50":>11} {"q95":>11}']
    for key, stats in group_stats(rows, part, axes, figure):
        cells = ' '.join(f'{_text(v):>{width}}' for v in key)
        if stats['n'] == 0:
            lines.append(f'  {cells} {0:>4} {"-":>11}')
            continue
        figures = ' '.join(f'{stats[k]:11.4g}' for k in ('mean', 'std', 'q05', 'q50', 'q95'))
        lines.append(f'  {cells} {stats["n"]:>4} {figures}')
    return lines


def _text(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)


def _plots(
    rows: dict[str, list[Any]],
    part: dict[str, Any],
    axes: Sequence[str],
    figure: str | None,
    heatmap: Sequence[str] | None,
    folder: Path,
) -> list[Path]:
    """A heat map over two grid axes (``heatmap``, or the first two with several values) and
    the figure's distribution per value of each grid axis."""
    if figure is None:
        return []
    from .plotting import pyplot, save

    plt = pyplot()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f'{folder}: cannot make the plots folder ({exc.strerror or exc})'
        raise InputFileError(msg) from None
    varied = [a for a in axes if len(part['grid'][a]) > 1]
    files = []
    pair = list(heatmap) if heatmap else varied[:2]
    if heatmap:
        if len(pair) != 2:
            msg = f'--heatmap takes two grid axes, X,Y; got {",".join(pair) or "none"}'
            raise ParameterError(msg)
        for axis in pair:
            if axis not in part['grid']:
                msg = f'--heatmap: {axis!r} is not a grid axis of part {part["name"]} ({", ".join(part["grid"])})'
                raise ParameterError(msg)
    if len(pair) == 2:
        x_axis, y_axis = pair
        xs, ys = part['grid'][x_axis], part['grid'][y_axis]
        grid = np.full((len(ys), len(xs)), np.nan)
        for key, stats in group_stats(rows, part['name'], pair, figure):
            if stats['n']:
                grid[ys.index(key[1]), xs.index(key[0])] = stats['mean']
        fig, ax = plt.subplots(figsize=(1.2 * len(xs) + 3, 0.8 * len(ys) + 2.5))
        image = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis')
        ax.set_xticks(range(len(xs)), [_text(v) for v in xs])
        ax.set_yticks(range(len(ys)), [_text(v) for v in ys])
        ax.set_xlabel(x_axis)
        ax.set_ylabel(y_axis)
        for (i, j), value in np.ndenumerate(grid):
            if math.isfinite(value):
                ax.text(j, i, f'{value:.3g}', ha='center', va='center', color='w', fontsize=8)
        fig.colorbar(image, ax=ax, label=f'{figure} (mean)')
        others = [a for a in varied if a not in pair]
        over = f'mean over {", ".join([*others, "seeds and draws"])}' if others else 'mean over seeds and draws'
        ax.set_title(f'{part["name"]}: {figure} over {x_axis} and {y_axis}\n({over})', fontsize=10)
        fig.tight_layout()
        files.append(save(fig, folder / f'{part["name"]}_heatmap_{x_axis}_{y_axis}.png'))
    for axis in varied:
        values = part['grid'][axis]
        data = [
            [
                float(v)
                for p, a, v in zip(rows['part'], rows[axis], rows[figure], strict=True)
                if p == part['name'] and a == value and v is not None and math.isfinite(v)
            ]
            for value in values
        ]
        fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(values) + 2), 3.5))
        ax.boxplot(data, tick_labels=[_text(v) for v in values])
        ax.set_xlabel(axis)
        ax.set_ylabel(figure)
        ax.set_title(f'{part["name"]}: {figure} per {axis}')
        ax.grid(alpha=0.3)
        fig.tight_layout()
        files.append(save(fig, folder / f'{part["name"]}_distribution_{axis}.png'))
    return files
