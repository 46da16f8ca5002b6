"""Your node in the bench: an outside node takes a box's place, held to the topic contract."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from piezo_bench.bag import open_reader

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / 'examples' / 'my_harvester.py'
BAD = Path(__file__).with_name('bad_harvester.py')


def test_the_example_harvester_gives_the_built_in_report_bit_for_bit(bench) -> None:  # type: ignore[no-untyped-def]
    mine = bench.run('road', duration_s=3.0, external={'harvester': [sys.executable, str(EXAMPLE)]})
    built_in = bench.run('road', duration_s=3.0)
    for part in ('ideal', 'measured', 'energy_balance'):
        assert mine[part] == built_in[part], part
    assert mine['harvested_J'] == built_in['harvested_J']


def test_the_example_imports_only_the_contract_and_the_frame_codec() -> None:
    text = EXAMPLE.read_text()
    ours = sorted(line.split()[1] for line in text.splitlines() if line.startswith('from piezo_bench'))
    assert ours == ['piezo_bench.contract', 'piezo_bench.frames']
    assert len(text.splitlines()) < 90  # about a page


def _cli_with(mode: str | None, tmp_path: Path, ros_env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """``run road --external harvester --bag`` with the bad harvester in ``mode`` (None: never started)."""
    domain = ros_env['ROS_DOMAIN_ID']
    args = [
        '--ros-args', '-r', '__node:=harvester', '--params-file', str(REPO / 'config' / 'road.yaml'),
        '-p', 'use_sim_time:=true',
    ]  # fmt: skip
    node = None
    if mode is not None:
        node = subprocess.Popen([sys.executable, str(BAD), mode, *args], env=ros_env, stderr=subprocess.DEVNULL)
    try:
        command = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--duration-s', '3']
        command += [
            '--external',
            'harvester',
            '--domain-id',
            domain,
            '--timeout-s',
            '8',
            '--bag',
            str(tmp_path / 'bag'),
        ]
        return subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=120, check=False)
    finally:
        if node is not None:
            node.terminate()
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:  # its DDS teardown hung (seen once in CI): not what is tested
                node.kill()
                node.wait(timeout=10)


@pytest.mark.parametrize(
    ('mode', 'reason'),
    [
        ('skip', 'external node harvester: /load/current: frame 4 came where frame 3 was due '
         '(a sequence number skipped)'),
        ('channels', 'external node harvester: /load/current: frame 0 has channels current_mA, power_W, energy_J; '
         'the contract says current_A, power_W, energy_J'),
        ('nan', 'external node harvester: /load/current: frame 2 holds non-finite values in power_W, energy_J'),
        (None, 'external node harvester did not appear on ROS domain'),
    ],
)  # fmt: skip
def test_an_outside_node_that_breaks_the_contract_is_named_and_the_bag_stands(
    mode: str | None, reason: str, ros_env: dict[str, str], tmp_path: Path
) -> None:
    result = _cli_with(mode, tmp_path, ros_env)
    assert result.returncode == 2, result.stderr
    error = [line for line in result.stderr.splitlines() if line.startswith('piezo-bench: error:')]
    assert len(error) == 1, result.stderr
    assert error[0].startswith(f'piezo-bench: error: {reason}'), error[0]
    assert 'Traceback' not in result.stderr
    assert 'start it as:' in result.stderr
    assert f'ROS_DOMAIN_ID={ros_env["ROS_DOMAIN_ID"]}' in result.stderr
    # the recorder closed the bag: its final metadata is block YAML, and it reads to its end
    assert (tmp_path / 'bag' / 'metadata.yaml').read_text().startswith('rosbag2_bagfile_information:')
    reader = open_reader(tmp_path / 'bag')
    try:
        topics = [connection.topic for connection, _, _ in reader.messages()]
    finally:
        reader.close()
    assert '/bench/config' in topics
    if mode is not None:
        assert '/load/current' in topics  # what the outside node sent, as it sent it


def test_no_process_is_left_after_a_failing_test(tmp_path: Path) -> None:
    """A user's test fails mid-run: every process the fixture started is gone after it."""
    pids = tmp_path / 'pids.txt'
    (tmp_path / 'test_fails.py').write_text(
        'import sys\n'
        f'def test_fails(bench):\n'
        f'    run = bench.run("road", duration_s=600.0, wait=False)\n'
        f'    bench.start([sys.executable, "-c", "import time; time.sleep(600)"])\n'
        f'    bench.wait_for("/efficiency")\n'
        f'    open({str(pids)!r}, "w").write(" ".join(map(str, bench.pids())))\n'
        f'    assert False, "the test fails here, mid-run"\n'
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith('PYTEST')}
    done = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(tmp_path / 'test_fails.py')],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 1, done.stdout[-2000:]
    started = [int(p) for p in pids.read_text().split()]
    assert len(started) >= 8  # six nodes, the server they were forked from and the test's own process
    alive = [pid for pid in started if Path(f'/proc/{pid}').exists()]
    assert alive == []
