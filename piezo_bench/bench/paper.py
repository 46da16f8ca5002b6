"""`piezo-bench paper [--quick]`: the sweeps behind the paper's tables, beside its values.

Steps (Tables 1, 2: 0.5-1.0 kN x the three loads), sines (Tables 3, 4: 1-5 Hz x
0.5-1.0 kN at 51.43 kOhm; the maps also 1.25 and 1.5 kN), roads (Table 8: classes A-E at
50 km/h, several seeds): the study ``config/paper.yaml`` (``paper_quick.yaml``), run as
``piezo-bench sweep`` runs a study, on a local Dask cluster, each printed beside
the published value with the relative difference. The UTM tables were measured in the lab,
so they are compared with the bench's *measured* figures; Table 8 was simulated, and both
of the bench's figures are shown. Efficiency maps as in Fig. 10-12 go to a PNG.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..share import share_file
from .sweep import SweepError

__all__ = ['PAPER', 'run_paper', 'study_file', 'sweep']

# The paper's published values (reference data, for comparison only).
PAPER: dict[str, dict[tuple[float, ...], tuple[float, ...]]] = {
    # Table 1 / 2, step: (F kN, R kOhm) -> (E_ele mJ, P_ele^ mW, E_mec mJ, P_mec^ mW)
    'step': {
        (0.50, 51.43): (0.594, 0.579, 15.241, 24.623),
        (0.50, 97.78): (0.519, 0.339, 15.163, 24.655),
        (0.50, 143.8): (0.470, 0.257, 15.540, 25.111),
        (0.75, 51.43): (1.397, 1.484, 31.997, 46.927),
        (0.75, 97.78): (1.213, 0.856, 28.925, 47.124),
        (0.75, 143.8): (1.090, 0.634, 29.246, 48.172),
        (1.00, 51.43): (2.450, 2.386, 45.359, 73.847),
        (1.00, 97.78): (2.123, 1.366, 44.665, 77.284),
        (1.00, 143.8): (1.908, 0.996, 44.807, 76.928),
    },
    # Table 3 / 4, sine at 51.43 kOhm: (f Hz, F kN) -> (E_ele mJ, P_ele^ mW, E_mec mJ, P_mec^ mW)
    'sine': {
        (1.0, 0.50): (0.22, 0.04, 11.01, 2.57),
        (2.0, 0.50): (0.34, 0.08, 21.11, 4.33),
        (3.0, 0.50): (0.39, 0.08, 32.04, 6.39),
        (4.0, 0.50): (0.41, 0.09, 42.91, 8.32),
        (5.0, 0.50): (0.42, 0.09, 53.81, 11.01),
        (1.0, 0.75): (0.57, 0.12, 20.80, 4.20),
        (2.0, 0.75): (0.94, 0.21, 41.34, 8.29),
        (3.0, 0.75): (1.20, 0.25, 65.24, 12.60),
        (4.0, 0.75): (1.26, 0.26, 88.67, 18.95),
        (5.0, 0.75): (1.28, 0.26, 112.59, 24.68),
        (1.0, 1.00): (1.02, 0.21, 31.14, 6.78),
        (2.0, 1.00): (1.70, 0.36, 61.94, 12.52),
        (3.0, 1.00): (1.93, 0.39, 92.34, 18.84),
        (4.0, 1.00): (2.02, 0.41, 123.14, 26.17),
        (5.0, 1.00): (2.08, 0.42, 155.62, 34.43),
    },
    # Table 8, road at 50 km/h: (class index,) -> (P_ele mW, P_mec mW, eta_NP %)
    'road': {
        (0.0,): (0.0271, 1.765, 1.536),
        (1.0,): (0.1108, 6.718, 1.650),
        (2.0,): (0.4774, 27.360, 1.745),
        (3.0,): (1.7541, 98.905, 1.774),
        (4.0,): (7.4179, 421.605, 1.759),
    },
}
CLASSES = 'ABCDE'
MAP_FORCES_KN = (0.5, 0.75, 1.0, 1.25, 1.5)
FREQUENCIES_HZ = (1.0, 2.0, 3.0, 4.0, 5.0)


def _diff(ours: float | None, theirs: float) -> str:
    if ours is None or not math.isfinite(ours) or theirs == 0:
        return '-'
    return f'{100 * (ours / theirs - 1):+.0f}%'


def _cells(ours: tuple[float, ...], paper: tuple[float, ...]) -> str:
    return ' | '.join(f'{o:8.3f} {p:8.3f} {_diff(o, p):>5}' for o, p in zip(ours, paper, strict=True))


Sweep = tuple[
    dict[tuple[float, ...], dict[str, Any]], dict[tuple[float, ...], dict[str, Any]], dict[int, list[dict[str, Any]]]
]


def study_file(quick: bool) -> Path:
    """The paper's study (``config/paper.yaml``, or ``paper_quick.yaml``)."""
    return share_file('config', 'paper_quick.yaml' if quick else 'paper.yaml')


def sweep(quick: bool, workers: int | None = None) -> Sweep:
    """Run the paper's study as ``piezo-bench sweep`` does (a local Dask cluster of ``workers``
    processes): reports by (F, R) step, (f, F) sine, and class index road (one per seed)."""
    from .study import load_study
    from .sweep import ResultStore, run_sweep

    with tempfile.TemporaryDirectory(prefix='piezo_bench_paper_') as folder:
        outcome = run_sweep(load_study(study_file(quick)), Path(folder) / 'rows', workers=workers)
        if outcome.failed:
            msg = f'the paper study failed in {len(outcome.failed)} cells, first: {outcome.failed[0]}'
            raise SweepError(msg)
        rows = ResultStore(Path(folder) / 'rows').read().to_pylist()
    step: dict[tuple[float, ...], dict[str, Any]] = {}
    sine: dict[tuple[float, ...], dict[str, Any]] = {}
    roads: dict[int, list[dict[str, Any]]] = {}
    for row in rows:
        report = _report_of(row)
        if row['part'] == 'step':
            step[(row['force_kn'], row['load_kohm'])] = report
        elif row['part'] == 'sine':
            sine[(row['frequency_hz'], row['force_kn'])] = report
        else:
            roads.setdefault(CLASSES.index(row['road_class']), []).append(report)
    return step, sine, roads


def _report_of(row: dict[str, Any]) -> dict[str, Any]:
    """A row's figures as the report's sections (``measured.P_ele_W`` -> ``['measured']['P_ele_W']``)."""
    report: dict[str, Any] = {}
    for column, value in row.items():
        section, _, name = column.partition('.')
        if section in ('ideal', 'measured') and value is not None:
            report.setdefault(section, {})[name] = value
    return report


def _utm_table(
    title: str,
    key_header: str,
    key_text: Callable[[tuple[float, ...]], str],
    paper: dict[tuple[float, ...], tuple[float, ...]],
    ours: dict[tuple[float, ...], dict[str, Any]],
) -> list[str]:
    """One of Tables 1-4: per-cycle energies and peaks, the bench's measured figures beside the paper's."""
    names = ('E_ele mJ', 'P_ele^ mW', 'E_mec mJ', 'P_mec^ mW')
    lines = [title, f'{key_header} | ' + ' | '.join(f'{name + " bench/paper":>23}' for name in names)]
    for key, published in paper.items():
        m = ours[key]['measured']
        figures = (m['E_ele_J'] * 1e3, m['P_ele_peak_W'] * 1e3, m['E_mec_in_J'] * 1e3, m['P_mec_peak_W'] * 1e3)
        lines.append(f'{key_text(key)} | {_cells(figures, published)}')
    return lines


def run_paper(quick: bool, out: Path | None, workers: int | None = None) -> str:
    """Run every sweep; return the printed tables; write the maps PNG into ``out``."""
    step, sine, roads = sweep(quick, workers)
    lines = _utm_table(
        'Tables 1 and 2: step excitation (bench: measured figures; paper: lab)',
        f'{"F kN":>5} {"R kOhm":>7}',
        lambda key: f'{key[0]:5.2f} {key[1]:7.2f}',
        PAPER['step'],
        step,
    )
    lines.append('')
    lines += _utm_table(
        'Tables 3 and 4: sine excitation at 51.43 kOhm (bench: measured figures; paper: lab)',
        f'{"f Hz":>5} {"F kN":>5}',
        lambda key: f'{key[0]:5.1f} {key[1]:5.2f}',
        PAPER['sine'],
        sine,
    )
    lines.append('')
    lines.append(f'Table 8: quarter car at 50 km/h, mean of {len(roads[0])} seeds (bench: ideal / measured; paper)')
    lines.append(f'{"class":>5} | {"P_ele mW":>30} | {"P_mec mW":>30} | {"eta_NP %":>30}')
    for index, paper in PAPER['road'].items():
        runs = roads[int(index[0])]
        cells = []
        for name, scale, theirs in (
            ('P_ele_W', 1e3, paper[0]),
            ('P_mec_in_W', 1e3, paper[1]),
            ('eta_NP', 1e2, paper[2]),
        ):
            ideal = sum(r['ideal'][name] for r in runs) / len(runs) * scale
            measured = sum(r['measured'][name] for r in runs) / len(runs) * scale
            cells.append(f'{ideal:8.4g} / {measured:8.4g} {theirs:7.4g} {_diff(measured, theirs):>4}')
        lines.append(f'{CLASSES[int(index[0])]:>5} | ' + ' | '.join(cells))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        path = _maps(step, sine, out)
        lines.append('')
        lines.append(f'efficiency maps written to {path}')
    return '\n'.join(lines)


def _maps(
    step: dict[tuple[float, ...], dict[str, Any]], sine: dict[tuple[float, ...], dict[str, Any]], out: Path
) -> Path:
    from .plotting import pyplot, save

    plt = pyplot()

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for force in MAP_FORCES_KN:
        e_ele = [sine[(f, force)]['measured']['E_ele_J'] * 1e3 for f in FREQUENCIES_HZ]
        e_mec = [sine[(f, force)]['measured']['E_mec_in_J'] * 1e3 for f in FREQUENCIES_HZ]
        eta = [sine[(f, force)]['measured']['eta_P'] * 1e2 for f in FREQUENCIES_HZ]
        axes[0, 0].plot(FREQUENCIES_HZ, e_ele, 'o-', label=f'{force:g} kN')
        axes[0, 1].plot(FREQUENCIES_HZ, e_mec, 'o-', label=f'{force:g} kN')
        axes[1, 1].plot(FREQUENCIES_HZ, eta, 'o-', label=f'{force:g} kN')
    for load in (51.43, 97.78, 143.8):
        forces = sorted({k[0] for k in step if k[1] == load})
        axes[1, 0].plot(
            forces, [step[(f, load)]['measured']['eta_P'] * 1e2 for f in forces], 'o-', label=f'{load:g} kOhm'
        )
    titles = [
        ('Fig. 10a: E_ele per cycle, sine', 'f [Hz]', 'E_ele [mJ]'),
        ('Fig. 10b: E_mec per cycle, sine', 'f [Hz]', 'E_mec,in [mJ]'),
        ('Fig. 11: eta_P, step', 'F_step [kN]', 'eta_P [%]'),
        ('Fig. 12: eta_P, sine', 'f [Hz]', 'eta_P [%]'),
    ]
    for ax, (title, xlabel, ylabel) in zip(axes.ravel(), titles, strict=True):
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle('Efficiency maps (bench, measured figures)')
    fig.tight_layout()
    return save(fig, out / 'efficiency_maps.png')
