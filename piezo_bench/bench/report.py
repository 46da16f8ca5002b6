"""`piezo-bench report BAG`: the paper-style tables of a recorded run, and its plots (PNG).

Plots, as in the paper: the time series of force, stroke, voltage and current (Fig. 5, 6,
15), the hysteresis loops displacement-force and displacement-voltage (Fig. 7), and for
road runs the road profile with its PSD against the ISO 8608 line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import BagError, export_columns, open_reader
from .plotting import pyplot, save

__all__ = ['ReportFiles', 'report_bag', 'stored_report_and_config']

ReportFiles = list[Path]


def stored_report_and_config(bag: Path) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The bag's final efficiency report and run configuration, if it recorded them."""
    report = None
    config: dict[str, Any] = {}
    reader = open_reader(bag)
    try:
        from ..bag import jazzy_typestore

        typestore = jazzy_typestore()
        wanted = [c for c in reader.connections if c.topic in ('/efficiency/report', '/bench/config')]
        for connection, _, raw in reader.messages(connections=wanted):
            text = typestore.deserialize_cdr(raw, connection.msgtype).data
            try:
                value = json.loads(text)
            except ValueError:
                msg = f'{bag}: {connection.topic} does not hold JSON'
                raise BagError(msg) from None
            if connection.topic == '/efficiency/report':
                report = value
            else:
                config = value
    finally:
        reader.close()
    return report, config


def report_bag(bag: Path, out_dir: Path | None) -> tuple[dict[str, Any] | None, dict[str, Any], ReportFiles]:
    """Read ``bag``; write the plots into ``out_dir`` (if given); return report, config, files.

    Without a stored final report (an imported measurement, a run cut short) the figures
    are computed from the measured signals the bag holds, as the lab did.
    """
    report, config = stored_report_and_config(bag)
    table = export_columns(bag)
    if report is None:
        report = _figures_from_measurements(table, config)
    files: ReportFiles = []
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        files = _plots(table, config, out_dir)
    return report, config, files


def _figures_from_measurements(table: dict[str, Any], config: dict[str, Any]) -> dict[str, Any] | None:
    from ..core.efficiency import MeasuredSignals, measured_figures

    names = ('measured_force', 'measured_velocity', 'measured_voltage', 'measured_current')
    if not all(name in table for name in names) or table['time_s'].size < 3:
        return None
    t = table['time_s']
    period = config.get('period_s')
    figures = measured_figures(
        MeasuredSignals(float(t[1] - t[0]), *(np.asarray(table[name]) for name in names)),
        float(period) if period else None,
    )
    return {'duration_s': float(t[-1] - t[0]), 'samples': int(t.size), 'ideal': None, 'measured': figures.to_dict()}


def _plots(table: dict[str, Any], config: dict[str, Any], out_dir: Path) -> ReportFiles:
    plt = pyplot()

    files: ReportFiles = []
    t = table['time_s']
    series = [
        ('force', 'force F [kN]', 1e-3),
        ('displacement', 'stroke x [um]', 1e6),
        ('voltage', 'voltage v_p [V]', 1.0),
        ('current', 'current i_p [mA]', 1e3),
    ]
    present = [s for s in series if s[0] in table]
    if present:
        fig, axes = plt.subplots(len(present), 1, sharex=True, figsize=(9, 2.2 * len(present)))
        for ax, (name, label, scale) in zip(np.atleast_1d(axes), present, strict=True):
            ax.plot(t, table[name] * scale, lw=0.8, label='ideal')
            if f'measured_{name}' in table:
                ax.plot(t, table[f'measured_{name}'] * scale, lw=0.6, alpha=0.8, label='measured')
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        np.atleast_1d(axes)[0].legend(loc='upper right')
        np.atleast_1d(axes)[-1].set_xlabel('time [s]')
        fig.suptitle("Port signals (cf. the paper's Fig. 5, 6, 15)")
        fig.tight_layout()
        files.append(save(fig, out_dir / 'time_series.png'))
    if 'displacement' in table and 'force' in table:
        fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
        x_um = table['displacement'] * 1e6
        left.plot(x_um, table['force'] * 1e-3, lw=0.7)
        left.set_xlabel('stroke x [um]')
        left.set_ylabel('force F [kN]')
        left.set_title('displacement-force')
        if 'voltage' in table:
            right.plot(x_um, table['voltage'], lw=0.7)
            right.set_xlabel('stroke x [um]')
            right.set_ylabel('voltage v_p [V]')
            right.set_title('displacement-voltage')
        for ax in (left, right):
            ax.grid(alpha=0.3)
        fig.suptitle("Hysteresis loops (cf. the paper's Fig. 7)")
        fig.tight_layout()
        files.append(save(fig, out_dir / 'hysteresis_loops.png'))
    if 'road_height' in table:
        files.append(_road_plot(plt, table, config, out_dir))
    if 'storage_voltage' in table:
        files.append(_storage_plot(plt, table, out_dir))
    return files


def _storage_plot(plt: Any, table: dict[str, Any], out_dir: Path) -> Path:
    """A circuit run's storage voltage and the energy harvested into storage and DC load."""
    t = table['time_s']
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(9, 4.5))
    top.plot(t, table['storage_voltage'], lw=0.8)
    top.set_ylabel('storage V_s [V]')
    harvested = table.get('dc_load_energy', 0.0) + table.get('storage_energy', 0.0) - table['storage_energy'][0]
    bottom.plot(t, harvested * 1e3, lw=0.8, label='into storage and DC load')
    if 'dc_load_energy' in table:
        bottom.plot(t, table['dc_load_energy'] * 1e3, lw=0.8, label='into the DC load')
    bottom.set_ylabel('energy [mJ]')
    bottom.set_xlabel('time [s]')
    bottom.legend(loc='upper left')
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.suptitle('Harvesting circuit: storage voltage and harvested energy')
    fig.tight_layout()
    return save(fig, out_dir / 'storage.png')


def _road_plot(plt: Any, table: dict[str, Any], config: dict[str, Any], out_dir: Path) -> Path:
    from ..core.params import RoadParams
    from ..core.road import iso8608_psd, spatial_psd

    t = table['time_s']
    h = float(t[1] - t[0])
    speed = float(config.get('speed_kmh', 50.0)) / 3.6
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7))
    top.plot(t * speed, table['road_height'] * 1e3, lw=0.7)
    top.set_xlabel('distance [m]')
    top.set_ylabel('road height x0 [mm]')
    top.grid(alpha=0.3)
    n, g = spatial_psd(table['road_height'], 1.0 / h, speed, segment_m=min(200.0, t[-1] * speed / 4))
    keep = n > 0
    bottom.loglog(n[keep], g[keep], lw=0.8, label='Welch PSD of the profile')
    road_class = str(config.get('road_class', 'C'))
    if not config.get('road_profile'):
        params = RoadParams(road_class=road_class)
        band = np.geomspace(0.01, 10.0, 100)
        bottom.loglog(band, iso8608_psd(params, band), 'k--', label=f'ISO 8608 class {road_class}')
    bottom.axvspan(0.05, 2.8, color='0.9', zorder=0)
    bottom.set_xlabel('spatial frequency n [cycles/m]')
    bottom.set_ylabel('G_d(n) [m^3]')
    bottom.grid(alpha=0.3, which='both')
    bottom.legend()
    fig.suptitle('Road profile and its PSD')
    fig.tight_layout()
    return save(fig, out_dir / 'road_psd.png')
