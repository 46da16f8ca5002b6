"""`piezo-bench import FILE.csv --out BAG`: a lab measurement as a bench bag.

The CSV holds ``time_s`` and any of ``force_N``, ``displacement_m`` (the stroke),
``voltage_V``, ``current_A``, uniformly sampled, in SI units. The bag holds them as the
DAQ node would publish them (``/daq/measured``: the force and the velocity processed as the
lab did, backward difference of the stroke and the 100 Hz Butterworth), plus the raw force
on ``/stack/force`` so that a replay can drive the transducer with it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..bag import SplitBagWriter
from ..csvio import InputFileError, read_columns
from ..frames import Frame, encode_cdr

__all__ = ['import_measurement']

OPTIONAL = ('force_N', 'displacement_m', 'voltage_V', 'current_A')


def import_measurement(csv: Path, out: Path, frame_size: int = 100, period_s: float | None = None) -> dict[str, object]:
    """Write the measurement in ``csv`` as the bag ``out``; return a summary."""
    from ..core.measurement import MeasurementChain
    from ..core.params import DaqParams

    cols = read_columns(csv, ('time_s',), OPTIONAL)
    present = [name for name in OPTIONAL if name in cols]
    if not present:
        msg = f'{csv}: no signal columns; expected any of {", ".join(OPTIONAL)} beside time_s'
        raise InputFileError(msg)
    t = cols['time_s']
    steps = np.diff(t)
    period = float(np.median(steps))
    if period <= 0.0:
        msg = f'{csv}: time_s does not increase'
        raise InputFileError(msg)
    irregular = np.flatnonzero(np.abs(steps - period) > 0.01 * period)
    if irregular.size:
        line = int(irregular[0]) + 3
        step = float(steps[irregular[0]])
        msg = f'{csv}: line {line}: not uniformly sampled (a time step of {step:.6g} s; the median is {period:.6g} s)'
        raise InputFileError(msg)
    rate = 1.0 / period
    n = t.size
    measured: dict[str, np.ndarray] = {}
    if 'force_N' in cols and 'displacement_m' in cols:
        chain = MeasurementChain(DaqParams(sample_rate_hz=rate, filter_cutoff_hz=min(100.0, 0.4 * rate)))
        measured['force_N'], measured['velocity_m_per_s'] = chain.condition(cols['force_N'], cols['displacement_m'])
    elif 'force_N' in cols:
        measured['force_N'] = cols['force_N']
    if 'displacement_m' in cols:
        measured['displacement_m'] = cols['displacement_m']
    if 'voltage_V' in cols:
        measured['voltage_V'] = cols['voltage_V']
    if 'current_A' in cols:
        measured['current_A'] = cols['current_A']
    config = {
        'scenario': 'measurement',
        'source_csv': str(csv),
        'sample_rate_hz': rate,
        'period_s': period_s,
        'channels': present,
    }
    bag = SplitBagWriter(out)
    try:
        from .. import __version__

        bag.set_custom_data('piezo_bench.version', __version__)
        bag.set_custom_data('piezo_bench.config', json.dumps(config))
        bag.add_topic('/daq/measured', 'std_msgs/msg/Float64MultiArray', [])
        if 'force_N' in cols:
            bag.add_topic('/stack/force', 'std_msgs/msg/Float64MultiArray', [])
        bag.add_topic('/bench/config', 'std_msgs/msg/String', [])
        from ..bag import jazzy_typestore

        typestore = jazzy_typestore()
        text = typestore.types['std_msgs/msg/String'](data=json.dumps(config))
        bag.write('/bench/config', 0, typestore.serialize_cdr(text, 'std_msgs/msg/String'))
        t0 = float(t[0])
        for k, first in enumerate(range(0, n, frame_size)):
            part = slice(first, min(first + frame_size, n))
            stamp = t0 + first * period
            channels = {name: values[part] for name, values in measured.items()}
            bag.write('/daq/measured', round(stamp * 1e9), encode_cdr(Frame.of(k, stamp, period, **channels)))
            if 'force_N' in cols:
                frame = Frame.of(k, stamp, period, force_N=cols['force_N'][part])
                bag.write('/stack/force', round(stamp * 1e9), encode_cdr(frame))
            if (k + 1) % 50 == 0:
                bag.split()
    finally:
        bag.close()
    return {'samples': n, 'sample_rate_hz': rate, 'channels': present, 'frames': -(-n // frame_size)}
