"""The composed bench (`--engine composed`): the node classes as components of one process.

Every test here runs real node code over real topics; the comparisons are against the
separate-process bench in the same domain, bit for bit.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from piezo_bench.bag import read_frame_topics
from piezo_bench.bench.runner import BenchError, BenchRunner
from piezo_bench.bench.scenario import RunConfig
from piezo_bench.nodes.composed import COMPONENTS


def _cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    domain = ['--domain-id', env['ROS_DOMAIN_ID']]
    return subprocess.run(
        [sys.executable, '-m', 'piezo_bench.bench.cli', *args, *domain],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def _run(env: dict[str, str], tmp_path: Path, engine: str, *args: str) -> tuple[dict[str, object], Path]:
    bag, report = tmp_path / f'{engine}_bag', tmp_path / f'{engine}.json'
    result = _cli(env, *args, '--engine', engine, '--bag', str(bag), '--report-json', str(report))
    assert result.returncode == 0, result.stderr
    return json.loads(report.read_text()), bag


def _assert_same_frames(a: Path, b: Path) -> None:
    first, second = read_frame_topics(a), read_frame_topics(b)
    assert set(first) == set(second)
    for topic in first:
        assert len(first[topic]) == len(second[topic]), topic
        for x, y in zip(first[topic], second[topic], strict=True):
            assert x.sequence == y.sequence
            assert (x.t0_s, x.period_s, x.channels) == (y.t0_s, y.period_s, y.channels)
            assert np.array_equal(x.values, y.values), (topic, x.sequence)


@pytest.mark.parametrize(
    'args',
    [
        ['run', 'road', '--road-class', 'C', '--duration-s', '4', '--seed', '3'],
        ['run', 'utm', '--force-kn', '1.0', '--frequency-hz', '3', '--duration-s', '2', '--circuit', 'bridge'],
    ],
    ids=['road', 'utm-bridge'],
)
def test_the_composed_bench_equals_the_node_bench_bit_for_bit(
    ros_env: dict[str, str], tmp_path: Path, args: list[str]
) -> None:
    nodes, nodes_bag = _run(ros_env, tmp_path, 'nodes', *args)
    composed, composed_bag = _run(ros_env, tmp_path, 'composed', *args)
    assert composed['engine'] == 'composed'
    for key in ('ideal', 'measured', 'energy_balance', 'samples', 'circuit', 'harvested_J'):
        assert composed[key] == nodes[key], key
    _assert_same_frames(nodes_bag, composed_bag)
    topics = set(read_frame_topics(composed_bag))
    assert ('/harvester/storage' in topics) == ('--circuit' in args)
    assert {'/stack/force', '/stack/voltage', '/load/current', '/daq/measured'} <= topics


def test_a_composed_replay_reproduces_the_recorded_run(ros_env: dict[str, str], tmp_path: Path) -> None:
    run, bag = _run(ros_env, tmp_path, 'nodes', 'run', 'road', '--duration-s', '3', '--seed', '5')
    replayed = tmp_path / 'replay.json'
    result = _cli(ros_env, 'replay', str(bag), '--engine', 'composed', '--report-json', str(replayed))
    assert result.returncode == 0, result.stderr
    again = json.loads(replayed.read_text())
    assert again['engine'] == 'composed (replay)'
    for key in ('ideal', 'measured', 'energy_balance', 'samples'):
        assert again[key] == run[key], key


def _composed_runner(tmp_path: Path, overrides: dict[str, dict[str, object]], frames: int) -> BenchRunner:
    return BenchRunner(
        'utm',
        overrides,
        domain_id=int(os.environ['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=frames,
        composed=True,
    )


def test_a_bad_parameter_in_the_composed_process_names_its_node(ros_env: dict[str, str], tmp_path: Path) -> None:
    overrides = RunConfig(scenario='utm', duration_s=2.0).node_overrides()
    overrides['daq'] = {'daq.filter_cutoff_hz': 900.0}
    with pytest.raises(BenchError) as failure:
        _composed_runner(tmp_path, overrides, 21).run()
    message = str(failure.value)
    assert message.startswith('the composed process (nodes utm, transducer, harvester, daq, efficiency_monitor)')
    assert 'status 2' in message
    assert '\n' not in message
    assert ': daq: error: ' in message
    assert 'filter_cutoff_hz' in message


def test_a_component_that_stops_itself_mid_run_is_named_with_its_own_words(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    overrides = RunConfig(scenario='utm', duration_s=2.0).node_overrides()
    overrides['daq'] = {'sample_rate_hz': 500.0}
    with pytest.raises(BenchError) as failure:
        _composed_runner(tmp_path, overrides, 21).run()
    assert str(failure.value).endswith(': daq: error: frames arrive at 1000.0 Hz, the DAQ samples at 500.0 Hz')


def test_interrupting_a_composed_run_closes_its_bag_and_leaves_no_process(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    logs, bag = tmp_path / 'logs', tmp_path / 'bag'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--duration-s', '3600', '--engine', 'composed',
         '--real-time', '--bag', str(bag), '--log-dir', str(logs), '--domain-id', ros_env['ROS_DOMAIN_ID']],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120.0
    while not bag.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(3.0)  # the run goes
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert sorted(p.name for p in logs.glob('*.log')) == ['composed.log']
    frames = read_frame_topics(bag)  # closed cleanly: readable, its frames in order
    forces = frames['/stack/force']
    assert len(forces) >= 10
    assert [f.sequence for f in forces] == list(range(len(forces)))
    # the composed process's command names its parameters file in the log folder
    assert subprocess.run(['pgrep', '-f', str(logs)], capture_output=True, text=True).stdout == ''


_FAILING_CLOSE = """
import os, signal, sys, threading
from piezo_bench.nodes.bench_node import BenchNode
from piezo_bench.nodes.lifecycle import run_nodes

class Failing(BenchNode):
    def __init__(self):
        super().__init__('failing')
    def close(self):
        raise OSError('disk full')

class Closing(BenchNode):
    def __init__(self):
        super().__init__('closing')
    def close(self):
        print('closing closed', flush=True)

threading.Timer(2.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
sys.exit(run_nodes([('failing', Failing), ('closing', Closing)], [sys.argv[0]]))
"""


def test_a_component_whose_close_fails_is_named_and_the_others_still_close(ros_env: dict[str, str]) -> None:
    result = subprocess.run(
        [sys.executable, '-c', _FAILING_CLOSE], capture_output=True, text=True, timeout=60, env=ros_env
    )
    assert result.returncode == 1, result.stderr
    assert 'failing: error: close failed: OSError: disk full' in result.stderr.splitlines()
    assert 'Traceback' not in result.stderr
    assert result.stdout.strip() == 'closing closed'


def test_the_composed_process_writes_one_profile(ros_env: dict[str, str], tmp_path: Path) -> None:
    overrides = RunConfig(scenario='utm', duration_s=1.0).node_overrides()
    runner = _composed_runner(tmp_path, overrides, 11)
    runner.profile_dir = tmp_path / 'profiles'
    runner.run()
    assert sorted(p.name for p in (tmp_path / 'profiles').iterdir()) == ['composed.prof']


def test_the_parameters_file_keeps_every_type(tmp_path: Path) -> None:
    """Strings stay strings (quoted: ROS reads a bare 1e5 or true as a number or a bool)."""
    import yaml

    from piezo_bench.bench.processes import write_parameters_file

    values = {'a': 'true', 'b': '1e5', 'c': '', 'road.seed': 3, 'road.speed': 13.9, 'on': False, 'sinks': ['x', 'y']}
    values |= {'live': True, 'live.port': 8765}  # a parameter that is also a prefix: dotted keys
    text = write_parameters_file(tmp_path / 'p.yaml', {'node': values}).read_text()
    read = yaml.safe_load(text)['node']['ros__parameters']
    assert read == {
        'a': 'true',
        'b': '1e5',
        'c': '',
        'road': {'seed': 3, 'speed': 13.9},
        'on': False,
        'sinks': ['x', 'y'],
        'live': True,
        'live.port': 8765,
    }
    assert "'1e5'" in text
    assert "'true'" in text


def test_the_composed_executable_refuses_unknown_nodes(ros_env: dict[str, str]) -> None:
    result = subprocess.run(
        [sys.executable, '-m', 'piezo_bench.nodes.composed', 'transducer', 'wheel', '--ros-args', '-p', 'a:=1'],
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_env,
    )
    assert result.returncode == 2
    known = ', '.join(COMPONENTS)
    assert result.stderr.strip() == f"composed: error: unknown node 'wheel'; give node names of: {known}"


def test_every_node_executable_is_a_component() -> None:
    """What `ros2 run` starts one by one, the composed process can host."""
    from test_packaging import _declared_nodes

    from piezo_bench.nodes.bench_node import BenchNode
    from piezo_bench.nodes.composed import component

    assert set(_declared_nodes()) == {*COMPONENTS, 'composed'}
    for name in COMPONENTS:
        assert issubclass(component(name), BenchNode), name
