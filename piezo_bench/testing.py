"""A pytest plugin for topic-level tests against the bench: the ``bench`` fixture.

Installed with the package (the ``pytest11`` entry point), so any test can ask for it::

    def test_my_harvester_matches_the_resistor(bench):
        mine = bench.run('road', duration_s=2.0, external={'harvester': [sys.executable, 'my_harvester.py']})
        theirs = bench.run('road', duration_s=2.0)
        assert mine['ideal']['P_ele_W'] == theirs['ideal']['P_ele_W']

The fixture gives the test a private ROS domain (localhost discovery, logs in the test's
``tmp_path``); `Bench.run` starts the bench's nodes in it — all but the ``external`` ones,
whose commands it starts itself with the arguments the runner asks for (or, given as
names only, that the test starts itself with `Bench.arguments`) — and returns the final
report, the dictionary ``piezo-bench run --report-json`` writes. `Bench.wait_for` and
`Bench.publish` talk to the bench's topics with plain rclpy, with the contract's QoS;
``bench.run(..., wait=False)`` runs in the background meanwhile. Every process the fixture
or its runs started is stopped, by its PID, when the test ends, passed or failed.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest

__all__ = ['Bench', 'BenchRun', 'bench']


class BenchRun:
    """A run going on in the background: `report` waits for its end."""

    def __init__(self, target: Any) -> None:
        self._result: dict[str, Any] | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, args=(target,), daemon=True)
        self._thread.start()

    def _main(self, target: Any) -> None:
        try:
            self._result = target()
        except BaseException as exc:  # handed to the test in report()
            self._error = exc

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)

    def report(self, timeout_s: float = 300.0) -> dict[str, Any]:
        """The run's final report; re-raises what stopped the run (a `BenchError` names the node)."""
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            msg = f'the bench run did not end within {timeout_s:g} s'
            raise TimeoutError(msg)
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result


class Bench:
    """The bench in a private ROS domain, for one test. See the module docstring."""

    def __init__(self, tmp_path: Path, domain_id: int) -> None:
        self.tmp_path = tmp_path
        self.domain_id = domain_id
        self.env = {
            **os.environ,
            'ROS_DOMAIN_ID': str(domain_id),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_LOG_DIR': str(tmp_path / 'ros_log'),
        }
        self.processes: list[subprocess.Popen[bytes]] = []
        self.runners: list[Any] = []
        self.background: list[BenchRun] = []
        self._runs = 0
        self._context: Any = None
        self._node: Any = None
        self._publishers: dict[str, Any] = {}

    # runs -------------------------------------------------------------------------------
    def _runner(
        self, scenario: str, external: Sequence[str], options: dict[str, Any], bag: Path | None = None
    ) -> tuple[Any, Any]:
        from .bench.runner import BenchRunner
        from .bench.scenario import RunConfig

        config = RunConfig(scenario=scenario, **options)
        self._runs += 1
        runner = BenchRunner(
            scenario,
            config.node_overrides(),
            bag=bag,
            domain_id=self.domain_id,
            log_dir=self.tmp_path / f'run_{self._runs}',
            total_frames=config.total_frames(),
            external=tuple(external),
            frame_size=config.frame_size,
            sample_rate_hz=config.sample_rate_hz,
        )
        self.runners.append(runner)
        return runner, config

    def arguments(self, name: str, scenario: str = 'road', **options: Any) -> list[str]:
        """The ROS arguments an outside node ``name`` needs in a run of ``scenario`` with ``options``."""
        runner, _ = self._runner(scenario, (name,), options)
        self.runners.pop()
        return runner.external_arguments(name)

    def run(
        self,
        scenario: str = 'road',
        *,
        external: Mapping[str, Sequence[str]] | Sequence[str] = (),
        wait: bool = True,
        bag: Path | None = None,
        **options: Any,
    ) -> Any:
        """Run ``scenario`` (``options``: `RunConfig`'s fields, e.g. ``duration_s``) and return its report.

        ``external``: names of nodes the test puts in itself, or name -> the command that
        starts it (the fixture adds the ROS arguments, starts it and stops it). With
        ``wait=False``, a `BenchRun` whose ``report()`` waits for the end.
        """
        from .bench.cli import node_run_report
        from .jsonio import json_safe

        runner, config = self._runner(scenario, list(external), options, bag)
        commands = external if isinstance(external, Mapping) else {}
        started = [
            self.start([*command, *runner.external_arguments(name)], log_name=name)
            for name, command in commands.items()
        ]

        def go() -> dict[str, Any]:
            try:
                outcome = runner.run()
            finally:
                _stop(started)  # an outside node belongs to its run: the next run must not meet it
            return json_safe(node_run_report(config, outcome, bag))  # type: ignore[no-any-return]

        if wait:
            return go()
        self.background.append(BenchRun(go))
        return self.background[-1]

    # processes --------------------------------------------------------------------------
    def start(self, command: Sequence[str], log_name: str = 'process') -> subprocess.Popen[bytes]:
        """Start ``command`` in the bench's domain; it is stopped when the test ends."""
        log = (self.tmp_path / f'{log_name}_{len(self.processes)}.log').open('wb')
        proc = subprocess.Popen(list(command), env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        self.processes.append(proc)
        return proc

    def pids(self) -> list[int]:
        """Every process started for this test so far: the runs' nodes (and the server they were
        forked from) and `start`'s."""
        nodes = [n.pid for r in self.runners for n in r.nodes if n.process]
        servers = [r.fork_server_pid for r in self.runners if r.fork_server_pid is not None]
        return [p.pid for p in self.processes] + nodes + servers

    # topics -----------------------------------------------------------------------------
    def _rclpy_node(self) -> Any:
        if self._node is None:
            import rclpy
            from rclpy.context import Context

            from .bench.graph import environment

            self._context = Context()
            with environment({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}):
                rclpy.init(context=self._context, domain_id=self.domain_id)
                self._node = rclpy.create_node(f'bench_test_{os.getpid()}', context=self._context)
        return self._node

    def wait_for(self, topic: str, msg_type: Any = None, timeout_s: float = 30.0) -> Any:
        """The first message on ``topic`` (a latched one's last), with the contract's QoS."""
        from rclpy.executors import SingleThreadedExecutor

        from .contract import TOPICS
        from .nodes.qos import message_class, topic_qos

        node = self._rclpy_node()
        got: list[Any] = []
        kind = msg_type or message_class(TOPICS[topic].msg_type)
        sub = node.create_subscription(kind, topic, got.append, topic_qos(topic))
        executor = SingleThreadedExecutor(context=self._context)
        executor.add_node(node)
        try:
            deadline = time.monotonic() + timeout_s
            while not got and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        finally:
            executor.remove_node(node)
            executor.shutdown()
            node.destroy_subscription(sub)
        if not got:
            msg = f'no message on {topic} within {timeout_s:g} s'
            raise TimeoutError(msg)
        return got[0]

    def publish(self, topic: str, message: Any) -> None:
        """Publish ``message`` on ``topic`` with the contract's QoS (latched topics keep it)."""
        from .nodes.qos import topic_qos

        if topic not in self._publishers:
            self._publishers[topic] = self._rclpy_node().create_publisher(type(message), topic, topic_qos(topic))
        self._publishers[topic].publish(message)

    # the end ----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop every process started for the test (SIGINT, then SIGKILL), then the rclpy context."""
        for runner in self.runners:
            runner.request_stop()  # a background run stops its nodes and ends
        for run in self.background:
            run.join(60.0)
        for runner in self.runners:
            runner.stop_all()
        _stop(self.processes)
        if self._context is not None:
            import rclpy

            self._node.destroy_node()
            rclpy.try_shutdown(context=self._context)


def _stop(processes: list[subprocess.Popen[bytes]]) -> None:
    """SIGINT each process still running, then SIGKILL what has not ended 10 s later; reap all."""
    for proc in processes:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in processes:
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10.0)


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[Bench]:
    """The bench in a private ROS domain for this test; everything it started is stopped after."""
    # 1-100: the domains ROS 2 calls safe on Linux (the ports of 102 and up may fall in the
    # ephemeral range); spread by process and test, so that concurrent test sessions differ
    domain = random.Random(f'{os.getpid()} {tmp_path}').randint(1, 100)
    fixture = Bench(tmp_path, domain)
    try:
        yield fixture
    finally:
        fixture.close()
