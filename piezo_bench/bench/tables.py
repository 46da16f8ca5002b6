"""Paper-style tables of a run's efficiency report (Tables 1-4 for UTM runs, 8 for roads)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ['format_circuit', 'format_energy_balance', 'format_report', 'format_road_table', 'format_utm_table']


def _fmt(value: Any, scale: float, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return f'{value * scale:.{digits}f}'


def format_road_table(report: Mapping[str, Any], road_label: str) -> str:
    """Table 8 columns: road class, mean P_ele [mW], mean P_mec [mW], eta_NP [%]."""
    return _mean_power_table(report, 'Table 8 style: quarter car with the PE stack', 'road', road_label)


def _mean_power_table(report: Mapping[str, Any], title: str, label_header: str, label: str) -> str:
    """Table 8's columns (mean powers over the run, eta_NP) after one labelling column."""
    width = max(6, len(label_header))
    lines = [
        title,
        f'{"signals":<10} {label_header:<{width}} {"P_ele (mW)":>11} {"P_mec,in (mW)":>14} '
        f'{"P_mec,net (mW)":>15} {"eta_NP (%)":>11}',
    ]
    for kind in ('ideal', 'measured'):
        fig = report.get(kind)
        if not fig:
            continue
        lines.append(
            f'{kind:<10} {label:<{width}} {_fmt(fig["P_ele_W"], 1e3, 4):>11} '
            f'{_fmt(fig["P_mec_in_W"], 1e3, 3):>14} {_fmt(fig["P_mec_net_W"], 1e3, 3):>15} '
            f'{_fmt(fig["eta_NP"], 1e2, 3):>11}'
        )
    return '\n'.join(lines)


def format_utm_table(report: Mapping[str, Any], force_kn: float, load_kohm: float) -> str:
    """Tables 1-4 columns: energies per cycle [mJ], peak powers [mW], eta_P [%]."""
    lines = [
        'Tables 1-4 style: PE stack in the UTM (energies per cycle, peaks within a cycle)',
        f'{"signals":<10} {"F (kN)":>7} {"R (kOhm)":>9} {"E_ele (mJ)":>11} {"P_ele^ (mW)":>12} '
        f'{"E_mec,in (mJ)":>14} {"P_mec^ (mW)":>12} {"eta_P (%)":>10} {"cycles":>7}',
    ]
    for kind in ('ideal', 'measured'):
        fig = report.get(kind)
        if not fig:
            continue
        lines.append(
            f'{kind:<10} {_fmt(force_kn, 1.0, 2):>7} {_fmt(load_kohm, 1.0, 2):>9} '
            f'{_fmt(fig.get("E_ele_J"), 1e3, 4):>11} '
            f'{_fmt(fig.get("P_ele_peak_W"), 1e3, 4):>12} {_fmt(fig.get("E_mec_in_J"), 1e3, 3):>14} '
            f'{_fmt(fig.get("P_mec_peak_W"), 1e3, 3):>12} {_fmt(fig.get("eta_P"), 1e2, 3):>10} '
            f'{fig.get("cycles", "-")!s:>7}'
        )
    return '\n'.join(lines)


def format_energy_balance(balance: Mapping[str, float]) -> str:
    """The stack's energy balance over the run, in mJ."""
    return (
        'Energy balance (mJ): '
        f'E_mec,net {balance["mechanical_net_J"] * 1e3:.4f} = E_ele {balance["electrical_J"] * 1e3:.4f}'
        f' + E_damping {balance["damping_J"] * 1e3:.4f} + E_hysteresis {balance["hysteresis_J"] * 1e3:.4f}'
        f' + dE_stored {balance["stored_change_J"] * 1e3:.4f}'
        f'  (residual {balance["relative_residual"]:.2e} of the losses)'
    )


def _times(factor: float) -> str:
    return f'{factor:.0f}x' if factor >= 10 else f'{factor:.2g}x'


def format_circuit(circuit: Mapping[str, Any]) -> str:
    """The harvesting circuit's figures: where the electrical energy went."""
    params = ', '.join(f'{k} {v:g}' if isinstance(v, float) else f'{k} {v}' for k, v in circuit['parameters'].items())
    balance = circuit['energy_balance']
    if circuit.get('name') == 'resistive':
        return (
            f'Circuit: the resistor ({params}) takes all of E_ele, {balance["electrical_J"] * 1e3:.4f} mJ: '
            f'P_dc_load {circuit["P_dc_load_W"] * 1e3:.4f} mW'
        )
    wakes = ''
    if circuit['parameters'].get('dc_load') == 'sensor':
        wakes = f'; sensor wakes {circuit["sensor_wakes"]} ({circuit["sensor_wakes_per_min"]:.1f} per minute)'
    lines = [
        f'Circuit: {params}',
        f'  P into storage {circuit["P_into_storage_W"] * 1e3:.4f} mW, P DC load {circuit["P_dc_load_W"] * 1e3:.4f} mW,'
        f' losses: diodes {circuit["P_diodes_W"] * 1e3:.4f} mW, switch {circuit["P_switch_W"] * 1e3:.4f} mW',
        f'  storage at {circuit["storage_voltage_V"]:.3f} V at the end' + wakes,
        f'  E_ele {balance["electrical_J"] * 1e3:.4f} = E_dc_load {balance["dc_load_J"] * 1e3:.4f}'
        f' + E_diodes {balance["diodes_J"] * 1e3:.4f} + E_switch {balance["switch_J"] * 1e3:.4f}'
        f' + dE_storage {balance["storage_change_J"] * 1e3:.4f}'
        f' + dE_inductor {balance["inductor_change_J"] * 1e3:.4f} mJ'
        f'  (residual {balance["relative_residual"]:.2e})',
    ]
    return '\n'.join(lines)


def format_report(report: Mapping[str, Any], header: bool = True) -> str:
    """The whole printed report of a run, from its JSON form (``header``: the timing line)."""
    scenario = report.get('scenario', '')
    config = report.get('config', {})
    if scenario == 'road':
        label = 'profile' if config.get('road_profile') else str(config.get('road_class', '-'))
        table = format_road_table(report, label)
    elif any('E_ele_J' in (report.get(kind) or {}) for kind in ('ideal', 'measured')):  # periodic: per cycle
        force_kn = float(config.get('force_kn', math.nan))
        circuit = (report.get('circuit') or {}).get('name', 'resistive')
        load_kohm = float(config.get('load_kohm', math.nan)) if circuit == 'resistive' else math.nan  # '-': a circuit
        table = format_utm_table(report, force_kn, load_kohm)
    elif scenario == 'measurement':  # imported without --period-s: it may be a road's, or anything
        title = 'measurement without a period (import --period-s gives per-cycle figures): mean powers over it'
        table = _mean_power_table(report, title, 'source', 'lab')
    else:  # a step or a force profile has no cycle: the run's mean powers
        title = 'UTM run without a period (step or profile): mean powers over the run'
        table = _mean_power_table(report, title, 'F (kN)', _fmt(config.get('force_kn'), 1.0, 2))
    head = (
        f'{scenario} run, engine {report.get("engine")}: {report.get("duration_s", 0.0):.1f} s simulated '
        f'({report.get("samples")} samples); the engine ran {report.get("wall_time_s", 0.0):.2f} s, '
        f'{_times(report.get("real_time_factor", 0.0))} real time'
    )
    if report.get('command_wall_time_s'):
        head += (
            f'; the whole command {report["command_wall_time_s"]:.2f} s, '
            f'{_times(report.get("command_real_time_factor", 0.0))} real time'
        )
    lines = [head] if header else []
    lines.append(table)
    if report.get('energy_balance'):
        lines.append(format_energy_balance(report['energy_balance']))
    if report.get('circuit'):
        lines.append(format_circuit(report['circuit']))
    return '\n'.join(lines)
