"""The piezo-bench command as a user runs it, and the recorder's bags."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from piezo_bench.bag import read_frame_topics
from piezo_bench.bench.runner import BenchError, BenchRunner
from piezo_bench.bench.scenario import RunConfig
from piezo_bench.core.params import CircuitParams

REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, env: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'piezo_bench.bench.cli', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.mark.parametrize(
    ('args', 'needle'),
    [
        (['run', 'road', '--road-class', 'Z'], "--road-class must be one of ABCDEFGH, got 'Z'"),
        (['run', 'utm', '--load-kohm', '-3'], '--load-kohm must be > 0, got -3.0'),
        (['run', 'road', '--road-profile', '/no/such.csv'], '/no/such.csv: no such file'),
        (['run', 'utm', '--waveform', 'profile'], 'waveform profile needs --profile FILE.csv'),
        (['run', 'road', '--speed-kmh', '-5'], '--speed-kmh must be > 0, got -5.0'),
        (['run', 'road', '--speed', '-5'], '--speed-kmh must be > 0, got -5.0'),  # an abbreviation, named whole
        (['run', 'utm', '--force-kn', '40'], '--force-kn must lie in [0, 25] kN'),
        (['run', 'utm', '--frequency-hz', '0'], '--frequency-hz must be > 0, got 0.0'),
        (['run', 'utm', '--bag', '/proc/x'], '/proc/x: cannot create the bag folder'),
        (['run', 'road', '--engine', 'inprocess', '--bag', '/proc/x/y'], '/proc/x/y: cannot create the bag folder'),
        (['run', 'utm', '--engine', 'inprocess', '--duration-s', '1e7'], 'holds 1e+10 samples, about 3.73e+03 GiB'),
        (['run', 'road', '--duration-s', '1e12'], '--duration-s must be at most 1e+07 s (116 days), got 1e+12 s'),
        (['run', 'road', '--duration-s', 'inf'], '--duration-s must be a finite number > 0, got inf'),
        (['run', 'road', '--speed-kmh', 'nan'], '--speed-kmh must be a finite number > 0, got nan'),
        (
            ['run', 'utm', '--waveform', 'sine', '--cycles', '1000000000'],
            '--cycles must make a run of at most 1e+07 s (116 days); 1000000000 cycles last 5e+08 s',
        ),
        (['run', 'utm', '--cycles', '3', '--duration-s', '10'], '--cycles and --duration-s both set the run'),
        (['run', 'utm', '--force-kn', '0.05'], "--force-kn must be at least the sine's 0.1 kN pre-load, got 0.05"),
        # DDS would fail on these with a traceback or in its own words, after the nodes started
        (['run', 'road', '--domain-id', '-1'], '--domain-id must be a ROS domain in [0, 232], got -1'),
        (['run', 'road', '--domain-id', '300'], '--domain-id must be a ROS domain in [0, 232], got 300'),
        (['replay', 'no_bag', '--timeout-s', '0'], '--timeout-s must be a finite number > 0, got 0.0'),
        (['sweep', '--summary', 'x', '--heatmap', 'a,b', '--no-plots'], '--heatmap chooses the axes of a plot'),
    ],
)
def test_bad_input_gives_a_one_line_error(args: list[str], needle: str) -> None:
    result = _cli(*args)
    assert result.returncode == 2
    assert needle in result.stderr
    assert 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_core_parameter_is_named_by_the_option_that_sets_it() -> None:
    from piezo_bench.bench.cli import _as_typed, _long_options, build_parser

    parser = build_parser()
    args = parser.parse_args(['identify', 'run_bag', '--operators', '0'])
    message = _as_typed('n_operators must be an integer in [1, 10], got 0', args, _long_options(parser))
    assert message == '--operators must be an integer in [1, 10], got 0'


@pytest.mark.parametrize('circuit', ['bridge', 'sshi_parallel', 'sshi_series', 'sece'])
def test_the_command_lines_circuit_defaults_are_the_cores_to_the_bit(circuit: str) -> None:
    """``--storage-uf 100`` is CircuitParams' 100e-6 F, not an ulp off it: a bench run and an
    in-process engine given the core's defaults must run the same circuit."""
    for dc_load, options in (('resistor', {}), ('sensor', {'sensor_node': True})):
        given = RunConfig(scenario='road', circuit=circuit, **options).circuit_params()  # type: ignore[arg-type]
        assert given == CircuitParams(circuit=circuit, dc_load=dc_load)


def test_a_run_that_went_well_leaves_no_log_folder(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Without --log-dir the nodes log to a temporary folder; it goes with a run that went well."""
    out = tmp_path / 'run.json'
    run = ['run', 'utm', '--duration-s', '1', '--domain-id', ros_env['ROS_DOMAIN_ID'], '--report-json', str(out)]
    result = _cli(*run, env=ros_env)
    assert result.returncode == 0, result.stderr
    assert json.loads(out.read_text())['log_dir'] is None
    kept = tmp_path / 'logs'
    result = _cli(*run, '--log-dir', str(kept), env=ros_env)
    assert result.returncode == 0, result.stderr
    assert json.loads(out.read_text())['log_dir'] == str(kept)
    assert (kept / 'harvester.log').is_file()


def test_a_step_run_prints_its_mean_powers_not_a_table_of_dashes(tmp_path: Path) -> None:
    """A step has no cycle, so Tables 1-4 have nothing to show: the run's mean powers are printed."""
    out = tmp_path / 'step.json'
    result = _cli(
        'run', 'utm', '--waveform', 'step', '--duration-s', '2', '--engine', 'inprocess', '--report-json', str(out)
    )
    assert result.returncode == 0, result.stderr
    assert 'mean powers over the run' in result.stdout
    assert 'Tables 1-4 style' not in result.stdout
    ideal = json.loads(out.read_text())['ideal']
    assert f'{ideal["P_ele_W"] * 1e3:.4f}' in result.stdout
    assert f'{ideal["eta_NP"] * 1e2:.3f}' in result.stdout


def test_malformed_profile_csv_is_named(tmp_path: Path) -> None:
    bad = tmp_path / 'force.csv'
    bad.write_text('time_s,force_N\n0.0,100.0\n0.001,abc\n')
    result = _cli('run', 'utm', '--waveform', 'profile', '--profile', str(bad), '--engine', 'inprocess')
    assert result.returncode == 2
    assert f'{bad}: line 3: column force_N is not a number' in result.stderr


def test_the_main_job_runs_the_nodes_prints_the_report_and_leaves_a_bag(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    bag = tmp_path / 'road_c'
    report = tmp_path / 'report.json'
    result = _cli(
        'run', 'road', '--road-class', 'C', '--duration-s', '5', '--seed', '1',
        '--bag', str(bag), '--report-json', str(report), '--domain-id', os.environ['ROS_DOMAIN_ID'],
        env=ros_env,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert 'Table 8 style' in result.stdout
    data = json.loads(report.read_text())
    for key in ('scenario', 'engine', 'seed', 'duration_s', 'samples', 'wall_time_s', 'real_time_factor'):
        assert key in data
    assert data['engine'] == 'nodes'
    assert data['samples'] == 5001
    for kind in ('ideal', 'measured'):
        assert {'P_ele_W', 'P_mec_net_W', 'P_mec_in_W', 'eta_NP'} <= set(data[kind])
    assert data['energy_balance']['relative_residual'] < 5e-3
    # the bag opens with rosbags and the Jazzy typestore alone, and every message decodes
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    stamps: dict[str, int] = {}
    with Reader(bag) as reader:
        for connection, stamp, raw in reader.messages():
            typestore.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            stamps[connection.topic] = max(stamps.get(connection.topic, 0), stamp)
    # the report is stamped with the sim time of the last frame: the recorder took the frames first
    assert stamps['/efficiency/report'] == stamps['/road/height'] == 5_000_000_000
    text = (bag / 'metadata.yaml').read_text()
    assert text.startswith('rosbag2_bagfile_information:\n')  # the closed bag's is block YAML, for people
    metadata = yaml.safe_load(text)['rosbag2_bagfile_information']
    config = json.loads(metadata['custom_data']['piezo_bench.config'])
    assert counts['/road/height'] == counts['/stack/force'] == counts['/daq/measured'] == counts['/car/state'] == 51
    assert counts['/efficiency/report'] == 1
    assert counts['/bench/config'] == 1
    assert config['road_class'] == 'C'
    assert config['seed'] == 1


def test_the_recorder_holds_the_last_frame_until_the_runs_configuration_is_in_the_bag(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """The latched ``/bench/config`` can reach the recorder after a short run's frames (a slow
    discovery: seen once in the whole suite, and the replay of that bag ran the default
    circuit). The runner's recorder credits no frame (the last one ends the run) before the
    configuration is in the bag too."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String, UInt64

    from piezo_bench.bench.report import stored_report_and_config
    from piezo_bench.frames import Frame, encode_cdr
    from piezo_bench.nodes.recorder import RecorderNode

    bag = tmp_path / 'bag'
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        overrides = [
            Parameter('bag_path', value=str(bag)),
            Parameter('wait_for_config', value=True),
            Parameter('credit_topics', value=['/road/height']),
        ]
        recorder = RecorderNode(context=context, parameter_overrides=overrides)
        for sequence in range(2):
            frame = Frame(sequence, sequence * 0.1, 1e-3, ('height_m',), np.zeros((1, 100)))
            recorder._frame_callback('/road/height')(encode_cdr(frame))
        recorder._other_callback('/bench/end')(serialize_message(UInt64(data=2)))
        recorder._other_callback('/efficiency/report')(serialize_message(String(data='{}')))
        assert recorder.last_sequence == -1  # everything but the configuration: nothing is credited
        config = json.dumps({'circuit': 'bridge'})
        recorder._other_callback('/bench/config')(serialize_message(String(data=config)))
        assert recorder.last_sequence == 1
        recorder.close()
        recorder.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert stored_report_and_config(bag) == ({}, {'circuit': 'bridge'})


def test_a_recorder_hung_in_its_dds_teardown_is_ended_and_its_bag_stands(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    # the teardown hang is injected (test/hang_in_teardown.py): the real one is rare
    hanging = [sys.executable, str(Path(__file__).with_name('hang_in_teardown.py')), 'piezo_bench.nodes.recorder']
    bag = tmp_path / 'hung'
    config = RunConfig(scenario='road', duration_s=2.0)
    outcome = BenchRunner(
        'road',
        config.node_overrides(),
        bag=bag,
        domain_id=int(os.environ['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
        programs={'recorder': hanging},
    ).run()
    assert outcome.exit_codes['recorder'] == -signal.SIGALRM
    # the others end cleanly; a peer may meet the real, rare hang too (the recorder's leaving
    # DDS at the same time is what provokes it: seen once here), which its watchdog ends
    others = {n: c for n, c in outcome.exit_codes.items() if n != 'recorder'}
    assert set(others.values()) <= {0, -signal.SIGALRM}, others
    hung = sorted(n for n, c in outcome.exit_codes.items() if c == -signal.SIGALRM)
    assert len(outcome.warnings) == len(hung)
    assert any(w.startswith('node recorder hung in its DDS teardown after finishing') for w in outcome.warnings)
    assert 'most recent call first' in (tmp_path / 'logs' / 'recorder.log').read_text()  # the stacks
    with Reader(bag) as reader:  # the bag was closed before the watchdog was armed
        forces = [c for c in reader.connections if c.topic == '/stack/force']
        assert sum(1 for _ in reader.messages(connections=forces)) == config.total_frames()


def test_a_recorder_killed_outright_leaves_a_readable_bag(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / 'crash'
    config = RunConfig(scenario='road', duration_s=3600.0)
    overrides = config.node_overrides()
    overrides['recorder'] = {'split_frames': 10}
    runner = BenchRunner(
        'road',
        overrides,
        bag=bag,
        domain_id=int(os.environ['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
        timeout_s=5.0,
    )

    def kill_recorder() -> None:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            nodes = {n.name: n for n in runner.nodes}
            recorder = nodes.get('recorder')
            if recorder is not None and runner.started_at and time.monotonic() - runner.started_at > 2.0:
                os.kill(recorder.pid, signal.SIGKILL)
                return
            time.sleep(0.05)

    threading.Thread(target=kill_recorder, daemon=True).start()
    with pytest.raises(BenchError, match=r'node recorder \(pid \d+\) exited with status -9'):
        runner.run()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    sequences = []
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages(
            connections=[c for c in reader.connections if c.topic == '/stack/force']
        ):
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            sequences.append(int(msg.data[0]))
    assert len(sequences) >= 10  # at least one closed split survived
    assert sorted(sequences) == list(range(len(sequences)))  # and nothing in it is torn
    # what the recorder wrote while running is JSON, which is YAML with the same values
    text = (bag / 'metadata.yaml').read_text()
    assert yaml.safe_load(text) == json.loads(text)


def test_ci_runs_exactly_the_readme_test_command() -> None:
    ci = (REPO / '.ci' / 'run').read_text()
    readme = (REPO / 'README.md').read_text()
    command = ci.strip().splitlines()[-1]
    assert command in readme


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_bench_stops_every_node(ros_env: dict[str, str], tmp_path: Path, sig: int) -> None:
    logs = tmp_path / 'logs'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--duration-s', '3600', '--log-dir', str(logs),
         '--domain-id', os.environ['ROS_DOMAIN_ID'], '--bag', str(tmp_path / 'cut')],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as a script's background job
    )  # fmt: skip
    deadline = time.monotonic() + 120.0
    while not (logs / 'efficiency_monitor.log').exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(5.0)  # the nodes are up and running
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert 'piezo-bench: interrupted' in err
    node_logs = sorted(p.stem for p in logs.glob('*.log'))
    assert 'transducer' in node_logs
    assert _node_processes(os.environ['ROS_DOMAIN_ID']) == []
    # the bag stands, and its report says it holds part of the run
    report = _cli('report', str(tmp_path / 'cut'))
    assert report.returncode == 0, report.stderr
    assert re.search(r'cut short: the bag holds [0-9.]+ s of the 3600 s run and no final report', report.stdout)
    assert 'measured ' in report.stdout


def _node_processes(domain: str) -> list[int]:
    """PIDs of bench nodes running in ``domain`` (read from /proc: cmdline and environment)."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes()
            environ = (entry / 'environ').read_bytes().split(b'\0')
        except OSError:
            continue
        if b'piezo_bench.nodes.' in cmdline and f'ROS_DOMAIN_ID={domain}'.encode() in environ:
            found.append(int(entry.name))
    return found


def test_the_node_process_scan_sees_a_running_node(ros_env: dict[str, str]) -> None:
    """The check above can fail: it finds a node that is running."""
    proc = subprocess.Popen([sys.executable, '-m', 'piezo_bench.nodes.harvester'], env=ros_env)
    try:
        deadline = time.monotonic() + 30.0
        while proc.pid not in _node_processes(os.environ['ROS_DOMAIN_ID']) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.pid in _node_processes(os.environ['ROS_DOMAIN_ID'])
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def test_export_and_report_read_the_recorded_run(ros_env: dict[str, str], tmp_path: Path) -> None:
    from piezo_bench.core import SineExcitation, simulate_utm
    from piezo_bench.csvio import read_columns

    bag = tmp_path / 'utm'
    run = _cli(
        'run', 'utm', '--duration-s', '2', '--bag', str(bag), '--domain-id', os.environ['ROS_DOMAIN_ID'], env=ros_env
    )
    assert run.returncode == 0, run.stderr
    csv = tmp_path / 'utm.csv'
    result = _cli('export', str(bag), '--csv', str(csv))
    assert result.returncode == 0, result.stderr
    names = ('force', 'displacement', 'velocity', 'voltage', 'current')
    table = read_columns(csv, ('time_s', *names, *(f'measured_{n}' for n in names)))
    engine = simulate_utm(SineExcitation(1000.0, 2.0), 2.0)
    expected = engine.signals
    assert table['time_s'].size == 2001
    for name in names:
        np.testing.assert_allclose(table[name], expected[name], rtol=1e-12, atol=1e-18, err_msg=name)
        np.testing.assert_allclose(table[f'measured_{name}'], expected[f'measured_{name}'], rtol=1e-12, atol=1e-18)
    plots = tmp_path / 'plots'
    report = _cli('report', str(bag), '--out', str(plots))
    assert report.returncode == 0, report.stderr
    assert 'Tables 1-4 style' in report.stdout
    assert f'{100 * engine.report.ideal.eta_P:.3f}' in report.stdout  # the run's own eta_P
    for name in ('time_series.png', 'hysteresis_loops.png'):
        assert (plots / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bad_bags_get_a_one_line_error(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    empty = tmp_path / 'empty'
    empty.mkdir()
    foreign = tmp_path / 'foreign'
    typestore = get_typestore(Stores.ROS2_JAZZY)
    kind = 'std_msgs/msg/Float64MultiArray'
    with Writer(foreign, version=9) as writer:
        connection = writer.add_connection('/stack/force', kind, typestore=typestore)
        msg = typestore.types[kind](
            layout=typestore.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0), data=np.zeros(3)
        )
        writer.write(connection, 0, typestore.serialize_cdr(msg, kind))
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information: {version: 9, storage_identifier: mcap, relative_file_paths: [x.mcap]}\n'
    )
    (broken / 'x.mcap').write_bytes(b'\x89MCAP0\r\ntruncated')
    cases = [
        (tmp_path / 'missing', 'no such bag'),
        (empty, 'not a rosbag2 bag (no metadata.yaml)'),
        (foreign, 'topic /stack/force does not hold piezo_bench frames'),
        (broken, 'cannot be read'),
    ]
    for bag, needle in cases:
        result = _cli('export', str(bag), '--csv', str(tmp_path / 'out.csv'))
        assert result.returncode == 2, (bag, result.stderr)
        assert needle in result.stderr, (bag, result.stderr)
        assert 'Traceback' not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_a_lab_measurement_imports_into_a_bag_that_report_and_export_read(tmp_path: Path) -> None:
    from piezo_bench.core import SineExcitation, simulate_utm
    from piezo_bench.csvio import read_columns, write_columns

    lab = simulate_utm(SineExcitation(1000.0, 2.0), 3.0).signals  # stands in for a lab recording
    csv = tmp_path / 'lab.csv'
    write_columns(
        csv,
        {
            'time_s': lab['time'],
            'force_N': lab['force'],
            'displacement_m': lab['displacement'],
            'voltage_V': lab['voltage'],
            'current_A': lab['current'],
        },
    )
    bag = tmp_path / 'lab_bag'
    result = _cli('import', str(csv), '--out', str(bag), '--period-s', '0.5')
    assert result.returncode == 0, result.stderr
    assert '3001 samples at 1000 Hz' in result.stdout
    report = _cli('report', str(bag))
    assert report.returncode == 0, report.stderr
    assert 'measured' in report.stdout
    out = tmp_path / 'back.csv'
    assert _cli('export', str(bag), '--csv', str(out)).returncode == 0
    back = read_columns(out, ('time_s', 'measured_displacement', 'measured_voltage', 'measured_velocity'))
    np.testing.assert_allclose(back['measured_displacement'], lab['displacement'], rtol=1e-15)
    np.testing.assert_allclose(back['measured_voltage'], lab['voltage'], rtol=1e-15)
    # the velocity is derived as the lab did: the same chain applied to the ideal stroke
    np.testing.assert_allclose(back['measured_velocity'][1500:], lab['velocity'][1500:], rtol=0.05, atol=2e-6)
    # an export never overwrites a file (here the lab's own), and is refused before it writes anything
    before = csv.read_bytes()
    for args in (['--csv', str(csv)], ['--csv', str(tmp_path / 'new.csv'), '--foxglove', str(csv)]):
        refused = _cli('export', str(bag), *args)
        assert refused.returncode == 2
        assert refused.stderr.strip() == f'piezo-bench: error: {csv}: exists already; not overwriting it'
    assert csv.read_bytes() == before
    assert not (tmp_path / 'new.csv').exists()
    unwritable = _cli('export', str(bag), '--csv', '/proc/no/x.csv')
    assert unwritable.returncode == 2
    assert '/proc/no/x.csv: cannot write the CSV file' in unwritable.stderr
    assert 'Traceback' not in unwritable.stderr
    assert not [f.name for f in tmp_path.iterdir() if f.name.endswith('.partial')]
    # a lab bag holds a force, not a road: asked for the road, replay says so
    wrong = _cli('replay', str(bag), '--topics', '/road/height')
    assert wrong.returncode == 2
    assert f'{bag}: records no /road/height frames to replay' in wrong.stderr


def test_a_measurement_imported_without_a_period_is_not_called_a_utm_run(tmp_path: Path) -> None:
    from piezo_bench.core import StepExcitation, simulate_utm
    from piezo_bench.csvio import write_columns

    lab = simulate_utm(StepExcitation(1000.0), 1.0).signals
    csv = tmp_path / 'lab.csv'
    columns = {'time_s': 'time', 'force_N': 'force', 'displacement_m': 'displacement', 'voltage_V': 'voltage'}
    write_columns(csv, {name: lab[key] for name, key in columns.items()} | {'current_A': lab['current']})
    assert _cli('import', str(csv), '--out', str(tmp_path / 'bag')).returncode == 0
    report = _cli('report', str(tmp_path / 'bag'))
    assert report.returncode == 0, report.stderr
    assert 'measurement without a period (import --period-s gives per-cycle figures)' in report.stdout
    assert 'UTM' not in report.stdout


def test_import_refuses_a_non_uniform_time_base(tmp_path: Path) -> None:
    csv = tmp_path / 'jitter.csv'
    csv.write_text('time_s,force_N\n0.0,1.0\n0.001,2.0\n0.002,3.0\n0.0045,4.0\n0.0055,5.0\n')
    result = _cli('import', str(csv), '--out', str(tmp_path / 'bag'))
    assert result.returncode == 2
    assert f'{csv}: line 5: not uniformly sampled (a time step of 0.0025 s; the median is 0.001 s)' in result.stderr
    assert not (tmp_path / 'bag').exists()  # nothing half-written


@pytest.mark.parametrize(
    ('scenario_args', 'topic'),
    [(['road', '--duration-s', '4', '--seed', '3'], '/road/height'), (['utm', '--duration-s', '2'], '/stack/force')],
)
def test_replaying_a_bag_reproduces_its_run_exactly(
    ros_env: dict[str, str], tmp_path: Path, scenario_args: list[str], topic: str
) -> None:
    bag = tmp_path / 'original'
    first, second = tmp_path / 'first.json', tmp_path / 'second.json'
    domain = ['--domain-id', os.environ['ROS_DOMAIN_ID']]
    run = _cli('run', *scenario_args, '--bag', str(bag), '--report-json', str(first), *domain, env=ros_env)
    assert run.returncode == 0, run.stderr
    replay = _cli('replay', str(bag), '--topics', topic, '--report-json', str(second), *domain, env=ros_env)
    assert replay.returncode == 0, replay.stderr
    assert f'replay of {bag} ({topic})' in replay.stdout
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    for key in ('ideal', 'measured', 'energy_balance', 'samples'):
        assert a[key] == b[key], key


def test_a_recorded_replay_says_where_its_bag_went(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag, again, report = tmp_path / 'original', tmp_path / 'again', tmp_path / 'replay.json'
    run = _cli('run', 'utm', '--duration-s', '1', '--engine', 'inprocess', '--bag', str(bag))
    assert run.returncode == 0, run.stderr
    domain = ['--domain-id', os.environ['ROS_DOMAIN_ID']]
    replay = _cli('replay', str(bag), '--record', str(again), '--report-json', str(report), *domain, env=ros_env)
    assert replay.returncode == 0, replay.stderr
    assert f'bag written to {again}' in replay.stdout
    assert 'the whole command' in replay.stdout
    stored = json.loads(report.read_text())
    assert (stored['bag'], stored['replayed_from'], stored['engine']) == (str(again), str(bag), 'nodes (replay)')
    assert stored['command_wall_time_s'] >= stored['startup_s'] > 0.0
    assert read_frame_topics(again, {'/stack/force'})['/stack/force']  # the recording is a readable bag


def test_the_report_file_is_written_when_the_printout_is_not_read(tmp_path: Path) -> None:
    """``piezo-bench run ... --report-json F | head -1``: the reader gone must not cost the file."""
    report = tmp_path / 'report.json'
    command = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'utm', '--engine', 'inprocess']
    process = subprocess.Popen([*command, '--duration-s', '1', '--report-json', str(report)], stdout=subprocess.PIPE)
    assert process.stdout is not None
    process.stdout.close()  # before it prints anything: its first write meets a broken pipe
    assert process.wait(timeout=120) == 0
    assert json.loads(report.read_text())['duration_s'] == 1.0


def test_replay_refuses_a_bag_without_a_source_topic(tmp_path: Path) -> None:
    from piezo_bench.bag import SplitBagWriter

    bag = tmp_path / 'nothing'
    writer = SplitBagWriter(bag)
    writer.close()
    result = _cli('replay', str(bag))
    assert result.returncode == 2
    assert 'records no /road/height or /stack/force frames to replay' in result.stderr
    wrong = _cli('replay', str(bag), '--topics', '/stack/voltage')
    assert wrong.returncode == 2
    assert 'one source topic' in wrong.stderr


def test_the_inprocess_engine_leaves_the_same_kind_of_bag(ros_env: dict[str, str], tmp_path: Path) -> None:
    """--engine inprocess --bag writes the topics the nodes record: report, export, replay read it."""
    bag = tmp_path / 'inprocess'
    first = tmp_path / 'first.json'
    run = _cli(
        'run', 'utm', '--duration-s', '2', '--engine', 'inprocess', '--bag', str(bag), '--report-json', str(first)
    )
    assert run.returncode == 0, run.stderr
    assert f'bag written to {bag}' in run.stdout
    report = _cli('report', str(bag))
    assert report.returncode == 0, report.stderr
    assert 'Tables 1-4 style' in report.stdout
    assert _cli('export', str(bag), '--csv', str(tmp_path / 'x.csv')).returncode == 0
    second = tmp_path / 'second.json'
    replay = _cli(
        'replay', str(bag), '--report-json', str(second), '--domain-id', os.environ['ROS_DOMAIN_ID'], env=ros_env
    )
    assert replay.returncode == 0, replay.stderr
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    for name in ('P_ele_W', 'P_mec_net_W', 'P_mec_in_W', 'eta_P'):
        assert b['ideal'][name] == pytest.approx(a['ideal'][name], rel=1e-12), name


def test_identify_reads_bags_reports_and_writes_the_transducer_yaml(tmp_path: Path) -> None:
    bags = []
    for force in ('0.5', '1.0', '1.5'):
        bag = tmp_path / f'utm_{force}'
        run = _cli('run', 'utm', '--force-kn', force, '--cycles', '6', '--engine', 'inprocess', '--bag', str(bag))
        assert run.returncode == 0, run.stderr
        bags.append(bag)
    out = tmp_path / 'fitted.yaml'
    result = _cli('identify', str(bags[0]), str(bags[1]), '--validate', str(bags[2]), '--out', str(out))
    assert result.returncode == 0, result.stderr
    assert 'b ' in result.stdout
    assert 'not determined by these data' in result.stdout
    assert 'validation' in result.stdout
    stack = yaml.safe_load(out.read_text())['transducer']['ros__parameters']['stack']
    assert stack['coupling_n_per_v'] == pytest.approx(10.698, rel=0.01)
    assert sum(stack['hysteresis']['slopes_f']) == pytest.approx(4.3e-6, rel=0.02)
    assert stack['damping_n_s_per_m'] == pytest.approx(885.6)  # kept at the datasheet value

    # Current alone, from a lab CSV without a stroke column, with C freed: reported, not fitted.
    csv = tmp_path / 'x.csv'
    assert _cli('export', str(bags[1]), '--csv', str(csv)).returncode == 0
    table = np.genfromtxt(csv, delimiter=',', names=True)
    lab = tmp_path / 'lab.csv'
    rows = zip(table['time_s'], table['force'], table['measured_current'], strict=True)
    lab.write_text('time_s,force_N,current_A\n' + ''.join(f'{t:.17g},{f:.17g},{i:.17g}\n' for t, f, i in rows))
    imported = tmp_path / 'lab_bag'
    assert _cli('import', str(lab), '--out', str(imported)).returncode == 0
    alone = _cli('identify', str(imported), '--load-kohm', '51.43', '--current-only', '--fit', 'T,r,w,C')
    assert alone.returncode == 0, alone.stderr
    assert '(current only)' in alone.stdout
    combination = next(line for line in alone.stdout.splitlines() if line.startswith('determined only in combination'))
    assert 'T, C' in combination
    assert '(C kept at the start value)' in combination


def _bag_of_a_known_stack(path: Path, force_kn: float, f_hz: float, seed: int) -> Path:
    """A 10-cycle UTM sine of a stack that is not the datasheet's, measured with DAQ noise, as a bag."""
    from piezo_bench.bench.result_bag import write_result_bag
    from piezo_bench.core import DaqParams, HysteresisParams, SineExcitation, TransducerParams, simulate_utm
    from piezo_bench.jsonio import json_safe

    truth = TransducerParams(
        coupling_n_per_v=12.0, hysteresis=HysteresisParams((0.08, 0.25, 0.5), (1.5e-6, 1.0e-6, 2.8e-6))
    )
    result = simulate_utm(
        SineExcitation(force_kn * 1e3, f_hz), 10 / f_hz, transducer=truth, daq=DaqParams(noise_v=0.002, seed=seed)
    )
    config = {'scenario': 'utm', 'load_kohm': 51.43, 'force_kn': force_kn, 'frequency_hz': f_hz}
    write_result_bag(path, result.signals, json_safe(result.report.to_dict()), config, 100)
    return path


def test_identify_finds_a_known_stack_from_bags(tmp_path: Path) -> None:
    """The issue's test, end to end: bags of known parameters through the DAQ (ADC, filter,
    noise); T back within 5 %, the sum of w within 10 %, b flagged, a held-out 1.5 kN run's
    current within 5 % RMS."""
    fit_runs = [(0.5, 1.0), (0.75, 2.0), (1.0, 3.0), (1.25, 5.0)]
    bags = [_bag_of_a_known_stack(tmp_path / f'fit_{k}', f, hz, k) for k, (f, hz) in enumerate(fit_runs)]
    held_out = _bag_of_a_known_stack(tmp_path / 'held_out', 1.5, 2.0, 9)
    result = _cli('identify', *map(str, bags), '--validate', str(held_out), '--out', str(tmp_path / 'fitted.yaml'))
    assert result.returncode == 0, result.stderr
    values = {}
    for line in result.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and (parts[0] in ('b', 'T') or parts[0][:2] in ('r_', 'w_')):
            values[parts[0]] = (float(parts[1]), line)
    assert values['T'][0] == pytest.approx(12.0, rel=0.05)
    assert sum(v for name, (v, _) in values.items() if name.startswith('w_')) == pytest.approx(5.3e-6, rel=0.10)
    assert 'not determined by these data' in values['b'][1]
    validation = next(line for line in result.stdout.splitlines() if line.startswith('validation'))
    assert float(validation.split('current RMS error')[1].split('%')[0]) < 5.0


def test_identify_needs_a_current(tmp_path: Path) -> None:
    csv = tmp_path / 'no_current.csv'
    t = np.arange(2000) * 1e-3
    csv.write_text('time_s,force_N,displacement_m\n' + ''.join(f'{a},{500.0 + 100 * np.sin(a)},{1e-6}\n' for a in t))
    bag = tmp_path / 'bag'
    assert _cli('import', str(csv), '--out', str(bag)).returncode == 0
    result = _cli('identify', str(bag), '--load-kohm', '51.43')
    assert result.returncode == 2
    assert 'identification needs stroke and current' in result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize(
    'args',
    [
        ['run', 'utm', '--duration-s', '1'],
        ['run', 'utm', '--duration-s', '1', '--engine', 'inprocess'],
    ],
)
def test_an_existing_bag_is_never_overwritten(tmp_path: Path, args: list[str]) -> None:
    bag = tmp_path / 'kept'
    bag.mkdir()
    (bag / 'precious.txt').write_text('recorded data')
    result = _cli(*args, '--bag', str(bag))
    assert result.returncode == 2
    assert f'{bag}: exists already; not overwriting a bag' in result.stderr
    assert (bag / 'precious.txt').read_text() == 'recorded data'
    replay = _cli('replay', str(bag), '--record', str(bag))
    assert replay.returncode == 2
    assert 'exists already' in replay.stderr


FITTED_STACK = """transducer:
  ros__parameters:
    stack:
      mass_kg: 0.0158
      damping_n_s_per_m: 885.6
      stiffness_n_per_m: 2.596e8
      capacitance_f: 3.0e-6
      coupling_n_per_v: 12.0
      hysteresis:
        enabled: true
        thresholds_v: [0.1, 0.3]
        slopes_f: [2.0e-6, 3.0e-6]
"""


def test_stack_params_files_round_trip_and_bad_ones_are_named(tmp_path: Path) -> None:
    from piezo_bench.bench.stack_params import read_stack_params, transducer_params_yaml
    from piezo_bench.core import HysteresisParams, TransducerParams
    from piezo_bench.csvio import InputFileError

    for params in (
        TransducerParams(coupling_n_per_v=12.0, hysteresis=HysteresisParams((0.1, 0.3), (2e-6, 3e-6))),
        TransducerParams(hysteresis=HysteresisParams.disabled()),
    ):
        path = tmp_path / 'stack.yaml'
        path.write_text(transducer_params_yaml(params))
        assert read_stack_params(path) == params
    cases = {
        'missing.yaml': None,
        'not_yaml.yaml': 'transducer: [unclosed\n',
        'other.yaml': 'harvester:\n  ros__parameters:\n    load:\n      resistance_ohm: 1.0\n',
        'unknown.yaml': FITTED_STACK.replace('mass_kg', 'massa_kg'),
        'negative.yaml': FITTED_STACK.replace('capacitance_f: 3.0e-6', 'capacitance_f: -3.0e-6'),
        'word.yaml': FITTED_STACK.replace('coupling_n_per_v: 12.0', 'coupling_n_per_v: twelve'),
        'scalar.yaml': FITTED_STACK.replace('slopes_f: [2.0e-6, 3.0e-6]', 'slopes_f: 5.0e-6'),
    }
    needles = {
        'missing.yaml': 'cannot read the stack parameters',
        'not_yaml.yaml': 'not YAML',
        'other.yaml': 'no transducer: ros__parameters: stack: section',
        'unknown.yaml': 'unknown stack parameter(s) stack.massa_kg',
        'negative.yaml': 'capacitance_f',
        'word.yaml': "stack.coupling_n_per_v must be a number, got 'twelve'",
        'scalar.yaml': 'stack.hysteresis.slopes_f must be a list of numbers, got 5e-06',
    }
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(InputFileError, match=re.escape(needles[name])):
            read_stack_params(path)
    result = _cli('run', 'utm', '--engine', 'inprocess', '--stack-params', str(tmp_path / 'negative.yaml'))
    assert result.returncode == 2
    assert 'capacitance_f' in result.stderr
    assert 'Traceback' not in result.stderr


def test_run_with_the_stack_identify_wrote_through_both_engines(ros_env: dict[str, str], tmp_path: Path) -> None:
    """--stack-params gives both engines the fitted stack; the nodes still equal the engine."""
    from piezo_bench.core import HysteresisParams, SineExcitation, TransducerParams, simulate_utm

    stack_file = tmp_path / 'fitted.yaml'
    stack_file.write_text(FITTED_STACK)
    stack = TransducerParams(
        capacitance_f=3.0e-6, coupling_n_per_v=12.0, hysteresis=HysteresisParams((0.1, 0.3), (2e-6, 3e-6))
    )
    expected = simulate_utm(SineExcitation(1000.0, 2.0), 2.0, transducer=stack).report.to_dict()
    datasheet = simulate_utm(SineExcitation(1000.0, 2.0), 2.0).report.to_dict()
    assert abs(expected['ideal']['P_ele_W'] / datasheet['ideal']['P_ele_W'] - 1.0) > 0.05  # another stack indeed
    reports = {}
    for engine in ('inprocess', 'nodes'):
        out = tmp_path / f'{engine}.json'
        args = ['run', 'utm', '--duration-s', '2', '--engine', engine, '--stack-params', str(stack_file)]
        args += ['--bag', str(tmp_path / f'{engine}_bag')]
        result = _cli(*args, '--report-json', str(out), '--domain-id', os.environ['ROS_DOMAIN_ID'], env=ros_env)
        assert result.returncode == 0, result.stderr
        reports[engine] = json.loads(out.read_text())
    stack_file.unlink()  # a replay takes the stack from the bag, not from the file
    replayed = tmp_path / 'replayed.json'
    domain = os.environ['ROS_DOMAIN_ID']
    result = _cli(
        'replay', str(tmp_path / 'nodes_bag'), '--report-json', str(replayed), '--domain-id', domain, env=ros_env
    )
    assert result.returncode == 0, result.stderr
    reports['replay'] = json.loads(replayed.read_text())
    for engine, report in reports.items():
        assert report['config']['stack']['coupling_n_per_v'] == 12.0
        for name in ('P_ele_W', 'P_mec_net_W', 'P_mec_in_W', 'eta_P'):
            assert report['ideal'][name] == pytest.approx(expected['ideal'][name], rel=1e-9), (engine, name)


def test_the_cli_gives_back_the_callers_signal_handlers() -> None:
    """main() installs its own SIGINT and SIGTERM handlers while it runs, and restores the caller's."""
    from piezo_bench.bench.cli import main

    def mine(_signum: int, _frame: object) -> None:
        pass

    before = {sig: signal.signal(sig, mine) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert main(['run', 'road', '--duration-s', '-1']) == 2
        assert signal.getsignal(signal.SIGINT) is mine
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
