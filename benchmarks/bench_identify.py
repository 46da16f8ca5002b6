"""Speed of the identification: a fit on five 10-cycle sine runs (issue 5's benchmark).

Usage: python benchmarks/bench_identify.py

The runs are synthesised from Table 5 with other T and w_j, passed through the DAQ
(ADC steps); the fit starts from Table 5 and fits b, T, r_j, w_j.
"""

from __future__ import annotations

import time

import numpy as np

from piezo_bench.core import DaqParams, HysteresisParams, MeasurementChain, SineExcitation, TransducerParams
from piezo_bench.core.identify import Measurement, identify, predict

TRUTH = TransducerParams(
    coupling_n_per_v=12.0, hysteresis=HysteresisParams((0.08, 0.25, 0.5), (1.5e-6, 1.0e-6, 2.8e-6))
)


def main() -> None:
    runs = []
    for k, (force_kn, f_hz) in enumerate([(0.5, 1.0), (0.75, 2.0), (1.0, 3.0), (1.25, 4.0), (1.0, 5.0)]):
        t = np.arange(round(10 / f_hz * 1000) + 1) * 1e-3
        force = SineExcitation(force_kn * 1e3, f_hz).force(t)
        x, i = predict(TRUTH, Measurement(t, force, np.full(t.size, 1e-6), np.ones(t.size), 51430.0))
        m = MeasurementChain(DaqParams(noise_v=0.002, seed=k)).process(force, x, np.zeros_like(t), i)
        runs.append(Measurement(t, force, m.displacement, m.current, 51430.0, f'{force_kn} kN {f_hz} Hz'))
    samples = sum(r.time_s.size for r in runs)
    started = time.perf_counter()
    result = identify(runs)
    wall = time.perf_counter() - started
    print(f'five 10-cycle sine runs ({samples} samples): fit in {wall:.1f} s, {result.evaluations} model runs')
    print(
        f'T = {result.params.coupling_n_per_v:.4f} N/V (true 12.0), '
        f'sum w = {sum(result.params.hysteresis.slopes_f):.3e} F '
        f'(true 5.3e-06), undetermined: {", ".join(result.undetermined) or "none"}'
    )


if __name__ == '__main__':
    main()
