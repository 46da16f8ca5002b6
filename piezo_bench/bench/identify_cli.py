"""`piezo-bench identify BAG...`: fit the stack's parameters to recorded or imported UTM runs."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import BagError, read_frame_topics
from ..csvio import InputFileError
from .stack_params import transducer_params_yaml

__all__ = ['measurement_from_bag', 'run_identify']


def measurement_from_bag(bag: Path, load_kohm: float | None = None, need_stroke: bool = True) -> Any:
    """The force (``/stack/force``), stroke and current (``/daq/measured``) of a bag, as a run.

    Without ``need_stroke`` a bag without a stroke channel is read with the stroke as zeros.
    """
    from ..core.identify import Measurement
    from .report import stored_report_and_config

    frames = read_frame_topics(bag, {'/stack/force', '/daq/measured'})
    if '/stack/force' not in frames:
        msg = f'{bag}: no /stack/force frames (the force the stack was loaded with)'
        raise BagError(msg)
    if '/daq/measured' not in frames:
        msg = f'{bag}: no /daq/measured frames (the measured stroke and current)'
        raise BagError(msg)
    measured = frames['/daq/measured']
    for channel in ('displacement_m', 'current_A') if need_stroke else ('current_A',):
        if channel not in measured[0].channels:
            needs = 'stroke and current' if need_stroke else 'the current'
            msg = f'{bag}: /daq/measured has no {channel} channel; identification needs {needs}'
            raise BagError(msg)
    count = min(len(frames['/stack/force']), len(measured))
    force = np.concatenate([f.channel('force_N') for f in frames['/stack/force'][:count]])
    t = np.concatenate([f.times() for f in frames['/stack/force'][:count]])
    if 'displacement_m' in measured[0].channels:
        x = np.concatenate([f.channel('displacement_m') for f in measured[:count]])
    else:
        x = np.zeros_like(t)
    i = np.concatenate([f.channel('current_A') for f in measured[:count]])
    _, config = stored_report_and_config(bag)
    kohm = load_kohm if load_kohm is not None else config.get('load_kohm')
    if kohm is None:
        msg = f'{bag}: the bag does not say the load resistance; give --load-kohm'
        raise InputFileError(msg)
    return Measurement(t, force, x, i, float(kohm) * 1e3, str(bag))


def run_identify(
    bags: list[Path],
    validate: list[Path],
    operators: int,
    fit: tuple[str, ...],
    out: Path | None,
    plot_dir: Path | None,
    load_kohm: float | None,
    current_only: bool = False,
) -> str:
    """Fit, validate, write; return the printed summary."""
    from ..core.identify import identify, predict

    runs = [measurement_from_bag(bag, load_kohm, not current_only) for bag in bags]
    held_out = [measurement_from_bag(bag, load_kohm, not current_only) for bag in validate]
    result = identify(runs, fit=fit, n_operators=operators, use_displacement=not current_only)
    terms = 'current only' if current_only else 'current and displacement'
    lines = [
        f'identified from {len(runs)} run(s) ({terms}), eq. 17 cost {result.cost:.4e} ({result.evaluations} model runs)'
    ]
    lines.append(f'{"parameter":<10} {"value":>14} {"1-sigma":>12}')
    for name, value, spread in zip(result.names, result.values, result.relative_std, strict=True):
        sigma = '-' if not math.isfinite(spread) else f'{100 * spread:.2g} %'
        note = '  not determined by these data: kept at its start value' if name in result.undetermined else ''
        lines.append(f'{name:<10} {value:>14.6g} {sigma:>12}{note}')
    for combo in result.combinations:
        kept = [name for name in combo if name in result.undetermined]
        held = f' ({", ".join(kept)} kept at the start value)' if kept else ''
        lines.append(f'determined only in combination: {", ".join(combo)}{held}')
    lines.append(
        f'collinearity index of the fitted set: {result.collinearity:.1f} (a set above 20 is reported as a combination)'
    )
    for run in held_out:
        _, i_hat = predict(result.params, run)
        rms = float(np.sqrt(np.mean((run.current_a - i_hat) ** 2) / np.mean(run.current_a**2)))
        lines.append(f'validation {run.name}: current RMS error {100 * rms:.2f} %')
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(transducer_params_yaml(result.params), encoding='utf-8')
        lines.append(
            f'parameters written to {out} (run ... --stack-params {out}, or transducer --ros-args --params-file {out})'
        )
    if plot_dir is not None:
        lines.append(f'plot written to {_plot(result.params, [*runs, *held_out], plot_dir)}')
    return '\n'.join(lines)


def _plot(params: Any, runs: list[Any], out: Path) -> Path:
    from .plotting import pyplot, save

    plt = pyplot()

    from ..core.identify import predict

    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(runs), 2, figsize=(11, 2.6 * len(runs)), squeeze=False)
    for row, run in zip(axes, runs, strict=True):
        x_hat, i_hat = predict(params, run)
        if np.any(run.displacement_m != 0.0):  # a current-only run has no measured stroke
            row[0].plot(run.time_s, run.displacement_m * 1e6, lw=0.8, label='measured')
        row[0].plot(run.time_s, x_hat * 1e6, lw=0.8, ls='--', label='model')
        row[0].set_ylabel('x [um]')
        row[1].plot(run.time_s, run.current_a * 1e3, lw=0.8, label='measured')
        row[1].plot(run.time_s, i_hat * 1e3, lw=0.8, ls='--', label='model')
        row[1].set_ylabel('i [mA]')
        row[0].set_title(Path(run.name).name, fontsize=9, loc='left')
        for ax in row:
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    axes[-1][0].set_xlabel('time [s]')
    axes[-1][1].set_xlabel('time [s]')
    fig.suptitle("Measured and model displacement and current (cf. the paper's Fig. 8, 9)")
    fig.tight_layout()
    return save(fig, out / 'identification.png')
