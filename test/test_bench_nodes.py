"""The node bench: real executables as processes, real topic traffic, in a private domain."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import read_latched

from piezo_bench.bench.processes import node_command
from piezo_bench.bench.runner import BenchError, BenchRunner
from piezo_bench.bench.scenario import RunConfig
from piezo_bench.core import RoadParams, SineExcitation, simulate_road, simulate_road_split, simulate_utm
from piezo_bench.share import config_dir

FIGURES = ('P_ele_W', 'P_mec_net_W', 'P_mec_in_W', 'eta_NP')


def _runner(config: RunConfig, tmp_path: Path, **kwargs: object) -> BenchRunner:
    return BenchRunner(
        config.scenario,
        config.node_overrides(),
        domain_id=int(os.environ['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
        **kwargs,  # type: ignore[arg-type]
    )


def test_utm_run_through_every_node_equals_the_inprocess_engine(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='utm', waveform='sine', force_kn=1.0, frequency_hz=2.0, duration_s=3.0)
    outcome = _runner(config, tmp_path).run()
    expected = simulate_utm(SineExcitation(1000.0, 2.0), 3.0).report.to_dict()
    for kind in ('ideal', 'measured'):
        for name in (*FIGURES, 'E_ele_J', 'E_mec_in_J', 'P_ele_peak_W', 'eta_P'):
            assert outcome.report[kind][name] == pytest.approx(expected[kind][name], rel=1e-12), (kind, name)
    assert outcome.report['energy_balance']['relative_residual'] < 5e-3
    assert set(outcome.exit_codes.values()) == {0}
    if Path('/proc/self/stat').exists():  # each node's CPU during the run, for the benchmark
        assert set(outcome.node_cpu_s) == set(outcome.exit_codes)
        assert all(cpu is not None and 0.0 <= cpu < outcome.run_wall_s * 2 + 1.0 for cpu in outcome.node_cpu_s.values())


def test_a_utm_step_runs_through_every_node_to_its_decayed_end(ros_env: dict[str, str], tmp_path: Path) -> None:
    """After a step the current decays to ~1e-7 of the stack's states: the load-current check
    must still hold it against the announced law, not fail the run on rounding."""
    config = RunConfig(scenario='utm', waveform='step', force_kn=1.0, duration_s=2.0)
    outcome = _runner(config, tmp_path).run()
    assert set(outcome.exit_codes.values()) == {0}
    expected = simulate_utm(config.excitation(), 2.0).report.to_dict()
    for name in FIGURES:
        assert outcome.report['ideal'][name] == pytest.approx(expected['ideal'][name], rel=1e-12), name


def test_a_real_time_run_is_paced_to_the_wall_clock_and_computes_the_same(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """--real-time: the source keeps to the wall clock (a lower bound, safe on a busy machine)."""
    config = RunConfig(scenario='utm', waveform='sine', force_kn=1.0, frequency_hz=2.0, duration_s=1.5, real_time=True)
    outcome = _runner(config, tmp_path).run()
    assert outcome.run_wall_s >= 1.45  # its last frame is due 1.5 s (of sim time and wall time) after the first
    expected = simulate_utm(SineExcitation(1000.0, 2.0), 1.5).report.to_dict()
    for name in FIGURES:
        assert outcome.report['ideal'][name] == pytest.approx(expected['ideal'][name], rel=1e-12), name


def test_road_run_through_every_node_is_deterministic_and_matches_the_engines(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    config = RunConfig(scenario='road', road_class='C', seed=4, duration_s=8.0)
    first = _runner(config, tmp_path / 'a').run().report
    second = _runner(config, tmp_path / 'b').run().report
    split = simulate_road_split(RoadParams(road_class='C', seed=4), 8.0).report.to_dict()
    tight = simulate_road(RoadParams(road_class='C', seed=4), 8.0).report.to_dict()
    for name in FIGURES:
        assert first['ideal'][name] == second['ideal'][name], name  # same seed, same numbers
        assert first['measured'][name] == second['measured'][name], name
        assert first['ideal'][name] == pytest.approx(split['ideal'][name], rel=1e-12), name
        assert first['ideal'][name] == pytest.approx(tight['ideal'][name], rel=5e-3), name
        assert first['measured'][name] == pytest.approx(tight['measured'][name], rel=5e-3), name


def _act_when_running(runner: BenchRunner, name: str, sig: int, after_s: float) -> threading.Thread:
    """Send ``sig`` to node ``name`` once the run has been going for ``after_s``."""

    def act() -> None:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            nodes = {n.name: n for n in runner.nodes}
            started = runner.started_at
            if name in nodes and nodes[name].process is not None and started and time.monotonic() - started > after_s:
                os.kill(nodes[name].pid, sig)
                return
            time.sleep(0.05)

    thread = threading.Thread(target=act, daemon=True)
    thread.start()
    return thread


def test_a_killed_node_is_named_and_the_run_stops(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='road', duration_s=3600.0)
    runner = _runner(config, tmp_path, timeout_s=5.0)
    _act_when_running(runner, 'transducer', signal.SIGKILL, after_s=0.5)
    with pytest.raises(BenchError, match=r'node transducer \(pid \d+\) exited with status -9'):
        runner.run()
    assert all(n.exit_code() is not None for n in runner.nodes)  # everything we started is gone


def test_a_stalled_node_is_named(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='utm', duration_s=3600.0)
    runner = _runner(config, tmp_path, timeout_s=3.0)
    _act_when_running(runner, 'daq', signal.SIGSTOP, after_s=0.5)
    try:
        with pytest.raises(BenchError, match='node daq stopped consuming frames'):
            runner.run()
    finally:
        for node in runner.nodes:
            if node.process is not None and node.process.poll() is None:
                node.process.send_signal(signal.SIGCONT)
                node.process.kill()
                node.process.wait()


def test_an_invalid_parameter_stops_the_node_with_a_message(ros_env: dict[str, str]) -> None:
    result = subprocess.run(
        [sys.executable, '-m', 'piezo_bench.nodes.transducer', '--ros-args', '-p', 'stack.mass_kg:=-1.0'],
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_env,
    )
    assert result.returncode == 2
    assert 'parameter stack.mass_kg must be > 0, got -1.0' in result.stderr  # the node's own name for it
    assert 'Traceback' not in result.stderr


def test_an_invalid_parameter_fails_the_run_naming_node_and_parameter(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='utm', duration_s=2.0)
    overrides = config.node_overrides()
    overrides['daq'] = {'daq.filter_cutoff_hz': 900.0}
    runner = BenchRunner(
        'utm', overrides, domain_id=int(os.environ['ROS_DOMAIN_ID']), log_dir=tmp_path / 'logs', total_frames=20
    )
    with pytest.raises(BenchError, match=r'node daq .* status 2(.|\n)*filter_cutoff_hz'):
        runner.run()


def test_a_node_that_stops_itself_mid_run_is_named_with_its_own_words(ros_env: dict[str, str], tmp_path: Path) -> None:
    """A DAQ sampling at another rate than the frames stops at the first frame; the runner's
    error is the node's own line, not the traceback rclpy logs after it."""
    config = RunConfig(scenario='utm', duration_s=2.0)
    overrides = config.node_overrides()
    overrides['daq'] = {'sample_rate_hz': 500.0}
    runner = BenchRunner(
        'utm', overrides, domain_id=int(os.environ['ROS_DOMAIN_ID']), log_dir=tmp_path / 'logs', total_frames=21
    )
    with pytest.raises(BenchError) as failure:
        runner.run()
    message = str(failure.value)
    assert message.startswith('node daq')
    assert message.endswith(': daq: error: frames arrive at 1000.0 Hz, the DAQ samples at 500.0 Hz')
    assert '\n' not in message  # the node said why in one line: the runner's error is one line
    assert 'File "' not in message


def _read_latched(env: dict[str, str], node: str, topic: str, msg_type: Any, extra: list[str]) -> Any:
    """Start ``node`` with ``extra`` ROS arguments and read the first message it latches on ``topic``."""
    command = [sys.executable, '-m', f'piezo_bench.nodes.{node}', '--ros-args', *extra]
    return read_latched(env, command, topic, msg_type)[0]


def _read_law(env: dict[str, str], extra: list[str]) -> float:
    """Start the harvester with ``extra`` ROS arguments and read the conductance of its announced law."""
    from std_msgs.msg import String

    law = json.loads(_read_latched(env, 'harvester', '/load/law', String, extra).data)
    assert law['circuit'] == 'resistive'
    return 1.0 / float(law['resistance_ohm'])


def test_parameters_from_yaml_and_overrides_reach_the_node(ros_env: dict[str, str], tmp_path: Path) -> None:
    scenario = str(config_dir() / 'road.yaml')
    assert _read_law(ros_env, ['--params-file', scenario]) == pytest.approx(1 / 51430.0)
    assert _read_law(ros_env, ['--params-file', scenario, '-p', 'load.resistance_ohm:=97780.0']) == pytest.approx(
        1 / 97780.0
    )
    own = tmp_path / 'mine.yaml'
    own.write_text('harvester:\n  ros__parameters:\n    load:\n      resistance_ohm: 143800.0\n')
    assert _read_law(ros_env, ['--params-file', str(own)]) == pytest.approx(1 / 143800.0)


def test_the_transducer_node_loads_what_identify_writes(ros_env: dict[str, str], tmp_path: Path) -> None:
    """identify --out writes the transducer's parameters file: the node announces its law from it."""
    from std_msgs.msg import Float64MultiArray

    from piezo_bench.bench.stack_params import transducer_params_yaml
    from piezo_bench.core import HysteresisParams, TransducerParams
    from piezo_bench.frames import decode

    fitted = TransducerParams(
        coupling_n_per_v=12.0, capacitance_f=3.0e-6, hysteresis=HysteresisParams((0.1, 0.3), (2e-6, 3e-6))
    )
    params_file = tmp_path / 'fitted.yaml'
    params_file.write_text(transducer_params_yaml(fitted), encoding='utf-8')
    law = decode(
        _read_latched(ros_env, 'transducer', '/stack/law', Float64MultiArray, ['--params-file', str(params_file)])
    )
    stiffness = float(law.channel('stiffness_n_per_m')[0])
    assert stiffness == pytest.approx(fitted.stiffness_n_per_m + 12.0**2 / 3.0e-6, rel=1e-12)  # k + T^2 / C


def test_the_car_announces_its_strut_and_a_force_driven_stack_refuses_it(ros_env: dict[str, str]) -> None:
    """The quarter car latches its strut (k2, b2 of Table 7) on /strut/law; a transducer left at
    driven_by:=force (the UTM's) that hears it stops with one line that says what to set."""
    from std_msgs.msg import Float64MultiArray

    from piezo_bench.frames import decode

    road = ['--params-file', str(config_dir() / 'road.yaml')]
    strut = decode(_read_latched(ros_env, 'quarter_car', '/strut/law', Float64MultiArray, road))
    assert float(strut.channel('stiffness_n_per_m')[0]) == 50000.0
    assert float(strut.channel('damping_n_s_per_m')[0]) == 5000.0
    car = subprocess.Popen(
        [sys.executable, '-m', 'piezo_bench.nodes.quarter_car', '--ros-args', *road],
        env=ros_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        stack = subprocess.run(
            [sys.executable, '-m', 'piezo_bench.nodes.transducer', '--ros-args', *road, '-p', 'driven_by:=force'],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        car.terminate()
        car.wait(timeout=30)
    assert stack.returncode != 0
    assert 'this transducer is driven_by:=force (/stack/force): start it with -p driven_by:=strut' in stack.stderr
    assert 'Traceback' not in stack.stderr


def test_profile_dir_makes_every_node_write_its_profile(ros_env: dict[str, str], tmp_path: Path) -> None:
    """The developers' switch is a node parameter the runner passes on (--profile-dir)."""
    import pstats

    config = RunConfig(scenario='utm', duration_s=1.0)
    outcome = _runner(config, tmp_path, profile_dir=tmp_path / 'prof').run()
    assert sorted(p.stem for p in (tmp_path / 'prof').glob('*.prof')) == sorted(outcome.exit_codes)
    stats = pstats.Stats(str(tmp_path / 'prof' / 'transducer.prof'))
    assert any(name == '_advance' for (_, _, name) in stats.stats)  # type: ignore[attr-defined]


def test_every_node_of_a_run_gets_its_token_and_the_harvester_latches_it(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    from std_msgs.msg import String

    runner = BenchRunner('road', {}, log_dir=tmp_path / 'a')
    assert runner.run_token != BenchRunner('road', {}, log_dir=tmp_path / 'b').run_token  # one token a run
    assert {runner._parameters(name)['run'] for name in runner._node_list()} == {runner.run_token}
    # started as the runner starts it: a token of digits alone is still a string
    command = node_command('harvester', None, {'run': '12345678'})
    law = json.loads(read_latched(ros_env, command, '/load/law', String)[0].data)
    assert law['run'] == '12345678'


@pytest.mark.parametrize('node', ['transducer', 'efficiency_monitor'])
def test_a_law_from_another_run_stops_the_node_naming_it(node: str, ros_env: dict[str, str]) -> None:
    """A harvester of another run on the domain (a second bench, a leftover) is refused by name."""
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    command = [sys.executable, '-m', f'piezo_bench.nodes.{node}', '--ros-args', '-p', 'run:=0ur0wn00']
    proc = subprocess.Popen(command, env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        other = rclpy.create_node('other_runs_harvester', context=context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        law = {'circuit': 'resistive', 'resistance_ohm': 51430.0, 'run': '0ther0un'}
        other.create_publisher(String, '/load/law', qos).publish(String(data=json.dumps(law)))
        try:
            _, stderr = proc.communicate(timeout=30)  # the node waits for a law: it gets this one
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f'{node} took the law of another run: {proc.communicate()[1][-800:]}')
        other.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 1, stderr
    domain = ros_env['ROS_DOMAIN_ID']
    assert (
        f'{node}: error: /load/law came from another bench run (run 0ther0un; this is run 0ur0wn00): another '
        f'bench, or a node left from one, is on ROS_DOMAIN_ID={domain}; stop it or run on another domain'
    ) in stderr.splitlines()
    assert 'Traceback' not in stderr
