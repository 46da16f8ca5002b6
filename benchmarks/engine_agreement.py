"""How far the node bench's coupling is from the tightly coupled engine, circuit by circuit.

The node bench equals the split engine (`simulate_road_split`) bit for bit (tested), so this
compares that engine with `simulate_road`: ideal ``P_ele``, ``P_mec,in`` and, with a circuit,
``P_dc_load``, for every circuit with each DC load on a class C road (issue 13 asks 0.5 %),
and on a smooth 2 Hz sine profile with the switching detector's hysteresis at 0 and 2 N.

    .venv/bin/python benchmarks/engine_agreement.py [--duration-s 60] [--sample-rate-hz 1000]
"""

from __future__ import annotations

import argparse

import numpy as np

from piezo_bench.core import ProfileRoad, RoadParams, simulate_road, simulate_road_split
from piezo_bench.core.params import CircuitParams

LOADS: tuple[tuple[str, dict[str, object]], ...] = (
    ('resistor', {}),
    ('battery', {'dc_load': 'battery', 'battery_v': 3.0}),
    ('sensor', {'dc_load': 'sensor'}),
)
INTERFACE = ('bridge', 'sshi_parallel', 'sshi_series', 'sece')


def _gap(split: float, tight: float) -> str:
    return f'{split / tight - 1:+8.3%}' if tight != 0.0 else '     n/a'


def _row(label: str, road: RoadParams | ProfileRoad, duration_s: float, circuit: CircuitParams) -> None:
    tight = simulate_road(road, duration_s=duration_s, circuit=circuit)
    split = simulate_road_split(road, duration_s=duration_s, circuit=circuit)
    a, b = tight.report.ideal, split.report.ideal
    text = f'  {label:44s} P_ele {_gap(b.P_ele_W, a.P_ele_W)}   P_mec,in {_gap(b.P_mec_in_W, a.P_mec_in_W)}'
    if tight.circuit is not None and split.circuit is not None:
        text += f'   P_dc_load {_gap(split.circuit["P_dc_load_W"], tight.circuit["P_dc_load_W"])}'
    print(text, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--sample-rate-hz', type=float, default=1000.0)
    args = parser.parse_args()
    road = RoadParams(sample_rate_hz=args.sample_rate_hz)
    print(f'split engine (= node bench) against the coupled engine: class C, {args.duration_s:g} s')
    _row('resistive (51.43 kOhm)', road, args.duration_s, CircuitParams())
    for name in INTERFACE:
        for load, options in LOADS:
            _row(f'{name}, {load}', road, args.duration_s, CircuitParams(circuit=name, **options))  # type: ignore[arg-type]
    t = np.arange(0.0, 20.0 + 0.5 / args.sample_rate_hz, 1.0 / args.sample_rate_hz)
    sine = ProfileRoad(t, 0.005 * np.sin(2 * np.pi * 2.0 * t))
    print('a 2 Hz, 5 mm sine profile, 20 s, into a battery (10 V for the parallel SSHI, else 3 V)')
    for name in INTERFACE:
        volts = 10.0 if name == 'sshi_parallel' else 3.0
        for swing in (0.0, 2.0):
            params = CircuitParams(circuit=name, dc_load='battery', battery_v=volts, min_swing_n=swing)
            _row(f'{name}, min_swing_n {swing:g} N', sine, 20.0, params)


if __name__ == '__main__':
    main()
