"""An in-process run written as the bag the node bench would have recorded.

The frame topics ``report``, ``export`` and ``replay`` read, with the nodes' channels, frame
size and sim time, plus the configuration and the final report, so that they treat both
engines' bags alike. The node bench's plumbing between its own nodes (the laws, the strut's
blocked force, the residual force, ``/stack/circuit``) is not written.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import SplitBagWriter, jazzy_typestore
from ..frames import Frame, encode_cdr

__all__ = ['write_result_bag']

FRAME = 'std_msgs/msg/Float64MultiArray'


def _channels(signals: dict[str, np.ndarray], scenario: str, period_s: float) -> dict[str, dict[str, np.ndarray]]:
    force, velocity = signals['force'], signals['velocity']
    topics: dict[str, dict[str, np.ndarray]] = {
        '/stack/force': {'force_N': force},
        '/stack/motion': {'displacement_m': signals['displacement'], 'velocity_m_per_s': velocity},
        '/stack/voltage': {'voltage_V': signals['voltage']},
        '/load/current': {
            'current_A': signals['current'],
            'power_W': signals['voltage'] * signals['current'],
            'energy_J': np.concatenate([[0.0], np.cumsum(signals['step_electrical_J'][1:])]),
        },
        '/stack/energy': {
            'mechanical_J': signals['step_mechanical_J'],
            'electrical_J': signals['step_electrical_J'],
            'damping_J': signals['step_damping_J'],
            'hysteresis_J': signals['step_hysteresis_J'],
            'stored_J': signals['stored_energy'],
            'p_mec_W': force * velocity,
        },
    }
    if 'measured_force' in signals:
        topics['/daq/measured'] = {
            'force_N': signals['measured_force'],
            'displacement_m': signals['measured_displacement'],
            'velocity_m_per_s': signals['measured_velocity'],
            'voltage_V': signals['measured_voltage'],
            'current_A': signals['measured_current'],
            'sense_voltage_V': signals['measured_current'] * 5000.0,
        }
    if 'storage_voltage' in signals:  # an interface circuit (what the harvester node publishes)
        topics['/harvester/storage'] = {
            'storage_voltage_V': signals['storage_voltage'],
            'storage_J': signals['storage_energy'],
            'dc_load_J': np.cumsum(signals['step_dc_load_J']),
            'diodes_J': np.cumsum(signals['step_diodes_J']),
            'switch_J': np.cumsum(signals['step_switch_J']),
            'inductor_current_A': signals['inductor_current'],
            'sensor_wakes': np.cumsum(signals['sensor_wakes']),
        }
    if scenario == 'road':
        topics['/road/height'] = {'road_height_m': signals['road_height'], 'road_rate_m_per_s': signals['road_rate']}
        topics['/car/state'] = {
            'unsprung_displacement_m': signals['unsprung_displacement'],
            'sprung_displacement_m': signals['sprung_displacement'],
        }
    return topics


def write_result_bag(
    path: Path, signals: dict[str, np.ndarray], report: dict[str, Any], config: dict[str, Any], frame_size: int
) -> None:
    """Write the signals of an in-process run (with its exact step energies) as a bench bag."""
    scenario = str(config.get('scenario', 'road'))
    h = float(signals['time'][1] - signals['time'][0])
    topics = _channels(signals, scenario, h)
    typestore = jazzy_typestore()
    bag = SplitBagWriter(path)
    try:
        bag.set_custom_data('piezo_bench.config', json.dumps(config))
        for topic in topics:
            bag.add_topic(topic, FRAME, [])
        for topic in ('/bench/config', '/efficiency/report'):
            bag.add_topic(topic, 'std_msgs/msg/String', [])
        string = typestore.types['std_msgs/msg/String']
        bag.write('/bench/config', 0, typestore.serialize_cdr(string(data=json.dumps(config)), 'std_msgs/msg/String'))
        n = signals['time'].size
        for k, first in enumerate(range(0, n, frame_size)):
            part = slice(first, min(first + frame_size, n))
            stamp = first * h
            for topic, channels in topics.items():
                frame = Frame.of(k, stamp, h, **{name: values[part] for name, values in channels.items()})
                bag.write(topic, round(stamp * 1e9), encode_cdr(frame))
            if (k + 1) % 100 == 0:
                bag.split()
        end = round((n - 1) * h * 1e9)
        bag.write(
            '/efficiency/report', end, typestore.serialize_cdr(string(data=json.dumps(report)), 'std_msgs/msg/String')
        )
    finally:
        bag.close()
