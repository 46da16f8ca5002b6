"""The node processes forked from one preloaded interpreter (`piezo_bench.bench.forkserver`):
each its own process with its log, signals and exit status, and a bench that computes what
the bench of nodes started by their commands does."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from piezo_bench.bench.forkserver import ForkServer
from piezo_bench.bench.runner import BenchError, BenchRunner
from piezo_bench.bench.scenario import RunConfig


def _parent(pid: int) -> int:
    return int(Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[1])


def _wait_for_text(path: Path, text: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and text in path.read_text(errors='replace'):
            return
        time.sleep(0.05)
    raise AssertionError(f'{path} never said {text!r}: {path.read_text() if path.is_file() else "no log"}')


def test_a_forked_node_is_a_process_of_its_own(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Its own PID (a child of the server), its own log, SIGINT ends it cleanly, its status comes back."""
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server.log')
    try:
        log = tmp_path / 'harvester.log'
        node = server.spawn('piezo_bench.nodes.harvester', ['--ros-args', '-p', 'load.resistance_ohm:=1000.0'], log)
        assert node.pid != server.process.pid
        assert _parent(node.pid) == server.process.pid
        time.sleep(2.0)  # it starts and runs
        assert node.poll() is None
        with pytest.raises(subprocess.TimeoutExpired):
            node.wait(timeout=0.2)
        node.send_signal(signal.SIGINT)
        assert node.wait(timeout=30) == 0
        assert node.poll() == 0
        assert 'Traceback' not in log.read_text()
    finally:
        server.close()
    assert server.process.returncode == 0


def test_a_forked_node_that_fails_reports_its_status_and_its_words(ros_env: dict[str, str], tmp_path: Path) -> None:
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server.log')
    try:
        log = tmp_path / 'bad.log'
        bad = server.spawn('piezo_bench.nodes.harvester', ['--ros-args', '-p', 'load.resistance_ohm:=-5.0'], log)
        assert bad.wait(timeout=60) == 2  # a bad parameter (its arguments reached it): its own exit status
        _wait_for_text(log, 'harvester: error: ')
        assert 'resistance_ohm' in log.read_text()
        killed = server.spawn('piezo_bench.nodes.harvester', [], tmp_path / 'killed.log')
        time.sleep(1.0)
        killed.kill()
        assert killed.wait(timeout=30) == -signal.SIGKILL  # as Popen reports a signal
    finally:
        server.close()


def test_the_server_outlives_a_signal_to_its_group_and_its_children_get_theirs(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """SIGTERM or a hang-up to the whole process group (a CI cancel, a closed terminal) ends
    the nodes as it would nodes started by their commands; the server goes on reporting."""
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server.log')
    try:
        nodes = [server.spawn('piezo_bench.nodes.harvester', [], tmp_path / f'h{k}.log') for k in range(2)]
        time.sleep(2.0)
        os.kill(server.process.pid, signal.SIGTERM)
        os.kill(server.process.pid, signal.SIGHUP)
        nodes[0].send_signal(signal.SIGTERM)
        assert nodes[0].wait(timeout=30) == 0  # a node's own clean stop
        nodes[1].send_signal(signal.SIGHUP)
        assert nodes[1].wait(timeout=30) == -signal.SIGHUP  # the default disposition, as the command's process has
        assert server.process.poll() is None
        with pytest.raises(ProcessLookupError):
            nodes[0].send_signal(signal.SIGINT)  # through its pidfd: never to a process that took its PID
    finally:
        server.close()
    assert server.process.returncode == 0


def test_a_run_whose_server_dies_is_ended_naming_it(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='road', duration_s=3600.0, real_time=True)
    runner = BenchRunner(
        config.scenario,
        config.node_overrides(),
        domain_id=int(ros_env['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
    )
    killer = threading.Timer(
        0.5, lambda: _kill_when_started(runner)
    )  # once the nodes run, the server is killed as the OOM killer would
    killer.start()
    with pytest.raises(BenchError, match=r'^the node fork server \(pid \d+\) ended with status -9 while the nodes ran'):
        runner.run()
    killer.join()
    assert all(node.exit_code() is not None for node in runner.nodes)  # every node stopped


def _kill_when_started(runner: BenchRunner) -> None:
    deadline = time.monotonic() + 60.0
    while runner.started_at is None and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    assert runner.fork_server_pid is not None
    os.kill(runner.fork_server_pid, signal.SIGKILL)


def test_no_node_outlives_its_server(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Closed with a node still running (a caller that failed before stopping it): the node gets
    SIGINT from the server and stops cleanly; killed, the server's nodes are killed by `close`."""
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server.log')
    node = server.spawn('piezo_bench.nodes.harvester', [], tmp_path / 'left.log')
    time.sleep(2.0)
    server.close()
    assert node.poll() == 0  # its own clean stop, on the server's SIGINT
    assert not Path(f'/proc/{node.pid}').exists() or _parent(node.pid) != server.process.pid
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server2.log')
    orphan = server.spawn('piezo_bench.nodes.harvester', [], tmp_path / 'orphan.log')
    time.sleep(2.0)
    server.process.kill()  # the server dies first: its child is nobody's to stop but ours
    server.close()
    deadline = time.monotonic() + 10.0
    while Path(f'/proc/{orphan.pid}').exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not Path(f'/proc/{orphan.pid}').exists()


def test_a_spawn_the_server_answers_late_fails_and_its_child_is_killed(ros_env: dict[str, str], tmp_path: Path) -> None:
    """A stalled server (stopped here): the spawn gives up with its own error and cancels its
    request; the server kills the child it forks once it goes on, and the next spawn gets its own."""
    server = ForkServer(['piezo_bench.nodes.harvester'], ros_env, tmp_path / 'server.log')
    try:
        time.sleep(1.0)  # past its imports: it reads requests
        os.kill(server.process.pid, signal.SIGSTOP)
        try:
            with pytest.raises(
                OSError, match=r'^the node fork server did not start piezo_bench.nodes.harvester within 1 s'
            ):
                server.spawn('piezo_bench.nodes.harvester', [], tmp_path / 'late.log', timeout_s=1.0)
        finally:
            os.kill(server.process.pid, signal.SIGCONT)
        deadline = time.monotonic() + 30.0
        while -signal.SIGKILL not in server._codes.values() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert list(server._codes.values()) == [-signal.SIGKILL]  # the late child, killed
        bad = server.spawn(
            'piezo_bench.nodes.harvester', ['--ros-args', '-p', 'load.resistance_ohm:=-5.0'], tmp_path / 'bad.log'
        )
        assert bad.pid not in server._codes
        assert bad.wait(timeout=60) == 2  # its own status: the PID is that of the child it asked for
        assert 'resistance_ohm must be > 0' in (tmp_path / 'bad.log').read_text()
    finally:
        server.close()


def test_a_server_that_cannot_start_is_one_error_naming_why(ros_env: dict[str, str], tmp_path: Path) -> None:
    server = ForkServer(['piezo_bench.nodes.no_such_node'], ros_env, tmp_path / 'server.log')
    try:
        with pytest.raises(OSError, match=r'the node fork server ended before it started .*No module named'):
            server.spawn('piezo_bench.nodes.no_such_node', [], tmp_path / 'x.log')
    finally:
        server.close()


def test_forked_nodes_compute_what_nodes_started_by_their_commands_do(ros_env: dict[str, str], tmp_path: Path) -> None:
    config = RunConfig(scenario='road', duration_s=5.0, seed=4)
    reports = {}
    for fork in (True, False):
        runner = BenchRunner(
            config.scenario,
            config.node_overrides(),
            domain_id=int(ros_env['ROS_DOMAIN_ID']),
            log_dir=tmp_path / f'fork_{fork}',
            total_frames=config.total_frames(),
            fork_nodes=fork,
        )
        reports[fork] = runner.run().report
        assert (runner.fork_server_pid is not None) == fork
        assert (tmp_path / f'fork_{fork}' / 'forkserver.log').is_file() == fork
        assert all((tmp_path / f'fork_{fork}' / f'{node.name}.log').is_file() for node in runner.nodes)
    assert reports[True] == reports[False]
