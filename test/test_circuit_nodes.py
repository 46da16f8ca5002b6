"""Interface circuits in the node bench: real processes, the circuit's law on /load/law."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import read_latched
from std_msgs.msg import String

from piezo_bench.bag import read_frame_topics
from piezo_bench.core import RoadParams, SineExcitation, simulate_road_split, simulate_utm
from piezo_bench.core.params import CircuitParams


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'piezo_bench.bench.cli', *args], capture_output=True, text=True, timeout=300, env=env
    )


@pytest.mark.parametrize(
    ('circuit', 'options'),
    [
        (
            CircuitParams(circuit='bridge', dc_load='battery', battery_v=2.5),
            ['--circuit', 'bridge', '--battery-v', '2.5'],
        ),
        (CircuitParams(circuit='sshi_parallel'), ['--circuit', 'sshi_parallel']),
        (  # the README's: the bridge conducts microvolts above a 20 V clamp
            CircuitParams(circuit='sshi_parallel', dc_load='battery', battery_v=20.0),
            ['--circuit', 'sshi_parallel', '--battery-v', '20'],
        ),
        (
            CircuitParams(circuit='sshi_series', dc_load='sensor', gamma=0.6),
            ['--circuit', 'sshi_series', '--sensor-node', '--gamma', '0.6'],
        ),
        (
            CircuitParams(circuit='sece', dc_load_ohm=47e3, conversion_efficiency=0.9),
            ['--circuit', 'sece', '--dc-load-kohm', '47', '--conversion-efficiency', '0.9'],
        ),
    ],
)
def test_the_node_bench_runs_each_circuit_as_the_engine_does(
    ros_env: dict[str, str], tmp_path: Path, circuit: CircuitParams, options: list[str]
) -> None:
    """The transducer closes the circuit inside its step from the harvester's law; the node
    bench's report equals the engine it splits like (the force-driven stack) bit for bit."""
    report = tmp_path / 'report.json'
    domain = ['--domain-id', os.environ['ROS_DOMAIN_ID']]
    run = _cli('run', 'utm', '--cycles', '4', *options, '--report-json', str(report), *domain, env=ros_env)
    assert run.returncode == 0, run.stderr
    nodes = json.loads(report.read_text())
    engine = simulate_utm(SineExcitation(1000.0, 2.0), 2.0, circuit=circuit)
    assert engine.circuit is not None
    for key in ('P_dc_load_W', 'P_into_storage_W', 'P_diodes_W', 'P_switch_W', 'storage_voltage_V', 'sensor_wakes'):
        assert nodes['circuit'][key] == pytest.approx(engine.circuit[key], rel=1e-12, abs=1e-15), key
    assert nodes['ideal']['P_ele_W'] == pytest.approx(engine.report.ideal.P_ele_W, rel=1e-12)
    assert 'Circuit: circuit ' + circuit.circuit in run.stdout


def test_a_circuit_road_run_records_its_storage_and_replays_exactly(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag, first, second = tmp_path / 'run', tmp_path / 'first.json', tmp_path / 'second.json'
    domain = ['--domain-id', os.environ['ROS_DOMAIN_ID']]
    options = ['--circuit', 'bridge', '--sensor-node', '--duration-s', '8']
    run = _cli('run', 'road', *options, '--bag', str(bag), '--report-json', str(first), *domain, env=ros_env)
    assert run.returncode == 0, run.stderr
    frames = read_frame_topics(bag, {'/stack/circuit', '/harvester/storage'})
    storage = np.concatenate([f.channel('storage_voltage_V') for f in frames['/harvester/storage']])
    assert storage.size == 8001
    engine = simulate_road_split(RoadParams(), 8.0, circuit=CircuitParams(circuit='bridge', dc_load='sensor'))
    assert np.array_equal(storage, engine.signals['storage_voltage'])
    replay = _cli('replay', str(bag), '--report-json', str(second), *domain, env=ros_env)
    assert replay.returncode == 0, replay.stderr
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    assert a['circuit'] == b['circuit']
    assert a['ideal'] == b['ideal']


def test_the_harvester_announces_its_circuit_law(ros_env: dict[str, str]) -> None:
    command = [
        sys.executable,
        '-m',
        'piezo_bench.nodes.harvester',
        '--ros-args',
        '-p',
        'circuit:=sshi_parallel',
        '-p',
        'gamma:=0.8',
    ]
    law = json.loads(read_latched(ros_env, command, '/load/law', String)[0].data)
    assert law['circuit'] == 'sshi_parallel'
    assert law['gamma'] == 0.8
    assert CircuitParams(**law).gamma == 0.8


@pytest.mark.parametrize(
    ('parameter', 'words'),
    [
        ('circuit:=flux', "unknown circuit 'flux'"),
        ('gamma:=1.5', 'parameter gamma (inversion factor) must be in [0, 1), got 1.5'),
        ('diode_drop_v:=-0.2', 'diode_drop_v must be >= 0'),
        ('storage_f:=0.0', 'parameter storage_f must be > 0'),
        ('battery_v:=3.0', 'not a battery'),
    ],
)
def test_a_bad_circuit_parameter_stops_the_harvester_with_one_line(
    ros_env: dict[str, str], parameter: str, words: str
) -> None:
    command = [sys.executable, '-m', 'piezo_bench.nodes.harvester', '--ros-args', '-p', parameter]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, env=ros_env)
    assert result.returncode == 2
    assert words in result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize(
    ('args', 'words'),
    [
        (['--circuit', 'sshi_parallel', '--gamma', '1.0'], '--gamma (inversion factor) must be in [0, 1), got 1.0'),
        (['--circuit', 'bridge', '--diode-drop-v', '-1'], '--diode-drop-v must be >= 0, got -1.0'),
        (['--circuit', 'bridge', '--storage-uf', '0'], '--storage-uf must be > 0, got 0.0'),
        (['--circuit', 'bridge', '--storage-uf', '-5'], '--storage-uf must be > 0, got -5.0'),
        (['--circuit', 'bridge', '--storage-u', '0'], '--storage-uf must be > 0, got 0.0'),  # abbreviated
        (['--circuit', 'bridge', '--storage-uf', '1e400'], '--storage-uf must be a finite number > 0, got inf'),
        (['--circuit', 'sece', '--inversion-inductance-mh', '0'], '--inversion-inductance-mh must be > 0, got 0.0'),
        (['--circuit', 'sece', '--dc-load-kohm', '-1'], '--dc-load-kohm must be > 0, got -1.0'),
        (['--circuit', 'bridge', '--battery-v', '0'], '--battery-v must be > 0, got 0.0'),
        (['--circuit', 'bridge', '--battery-v', '-1'], '--battery-v must be > 0, got -1.0'),
        (['--battery-v', '3'], '--battery-v is a DC load behind an interface circuit'),
        # an option for a part the circuit does not have would be ignored: refused instead
        (['--gamma', '0.9'], '--gamma does not apply to the resistor load; it is for --circuit sshi_parallel or'),
        (['--circuit', 'bridge', '--gamma', '0.9'], '--gamma does not apply to --circuit bridge'),
        (['--circuit', 'sece', '--diode-drop-v', '0.3'], '--diode-drop-v does not apply to --circuit sece'),
        (['--circuit', 'bridge', '--min-swing-n', '5'], '--min-swing-n does not apply to --circuit bridge'),
        (
            ['--circuit', 'bridge', '--battery-v', '5', '--storage-uf', '10'],
            '--storage-uf does not apply with --battery-v',
        ),
        (
            ['--circuit', 'sece', '--load-kohm', '20'],
            "--load-kohm is the resistor's; the DC load behind --circuit sece",
        ),
    ],
)
def test_bad_circuit_options_are_one_line_errors(args: list[str], words: str) -> None:
    """Refused before any node starts, whichever the engine."""
    for engine in ('inprocess', 'nodes'):
        result = _cli('run', 'utm', '--engine', engine, *args)
        assert result.returncode == 2, result.stderr
        assert words in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_a_ring_too_lossless_for_its_diodes_is_named() -> None:
    result = _cli('run', 'utm', '--engine', 'inprocess', '--circuit', 'sshi_series', '--gamma', '0.9999')
    assert result.returncode == 2
    assert 'lower gamma or diode_resistance_ohm' in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ('args', 'words'),
    [
        (['--circuit', 'flux'], "argument --circuit: invalid choice: 'flux'"),
        (
            ['--circuit', 'bridge', '--battery-v', '20', '--dc-load-kohm', '47'],
            'argument --dc-load-kohm: not allowed with argument --battery-v',
        ),
    ],
)
def test_an_unknown_circuit_or_two_dc_loads_are_refused_by_the_command(args: list[str], words: str) -> None:
    result = _cli('run', 'road', *args)
    assert result.returncode == 2
    assert result.stderr.startswith(f'piezo-bench: error: {words}'), result.stderr
    assert result.stderr.rstrip().endswith('(see piezo-bench run road --help)')
    assert len(result.stderr.strip().splitlines()) == 1
