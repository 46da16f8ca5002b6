"""The node bench: start every node as its own process, run, watch, collect, stop.

The runner starts the node processes in a private ROS domain (localhost discovery only),
with the scenario's YAML file and ``-p`` overrides (each node's command, run by a child
forked from one preloaded interpreter, `piezo_bench.bench.forkserver`), waits until every node reports that its
inputs and outputs are matched, gives the source the go signal, and then watches: a node
that exits, or a frame flow that stops for ``timeout_s``, ends the run with the culprit
named. The efficiency monitor's final report ends it normally; every node then gets
SIGINT (the recorder closes its bag) and the runner returns the report.
"""

from __future__ import annotations

import os
import random
import secrets
import shlex
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..boundary import FrameCheck
from ..contract import TOPICS, frame_topics_of, ports_of
from ..foxglove_view import CIRCUIT_TOPICS, DEFAULT_TOPICS
from ..frames import CREDIT_WINDOW_FRAMES
from ..share import config_dir, share_file
from .forkserver import ForkServer
from .logs import log_lines
from .processes import NodeProcess, composed_command, node_command, param_text, write_parameters_file

if TYPE_CHECKING:  # rclpy loads when a run starts, not with the CLI
    from .graph import BenchGraph

__all__ = ['PIPELINES', 'SOURCES', 'BenchError', 'BenchRunner', 'RunOutcome']

#: Nodes of each scenario, upstream first (the order names the culprit of a stall).
PIPELINES: dict[str, tuple[str, ...]] = {
    'road': ('road_generator', 'quarter_car', 'transducer', 'harvester', 'daq', 'efficiency_monitor'),
    'utm': ('utm', 'transducer', 'harvester', 'daq', 'efficiency_monitor'),
}
SOURCES = {'road': 'road_generator', 'utm': 'utm'}
#: Nodes that only watch: no frame of the run waits for them, so none is watched for progress.
OBSERVERS = ('live_view',)


class BenchError(RuntimeError):
    """The run failed: a node died or stalled, or never became ready. The message names it."""


@dataclass
class RunOutcome:
    report: dict[str, Any]
    run_wall_s: float
    startup_s: float
    total_wall_s: float
    exit_codes: dict[str, int | None]
    log_dir: Path
    node_cpu_s: dict[str, float | None] = field(default_factory=dict)  # CPU from the go signal to the report
    warnings: list[str] = field(default_factory=list)  # problems that did not spoil the run


class BenchRunner:
    """Runs one scenario on the node bench."""

    def __init__(
        self,
        scenario: str,
        overrides: dict[str, dict[str, Any]],
        *,
        bag: Path | None = None,
        bag_storage: str = 'mcap',
        config_json: str = '{}',
        domain_id: int | None = None,
        log_dir: Path | None = None,
        timeout_s: float = 10.0,
        startup_timeout_s: float = 60.0,
        window: int = CREDIT_WINDOW_FRAMES,
        progress: Callable[[float], None] | None = None,
        total_frames: int = 0,
        source: str | None = None,
        programs: dict[str, list[str]] | None = None,
        profile_dir: Path | None = None,
        external: tuple[str, ...] = (),
        live: dict[str, Any] | None = None,
        frame_size: int = 100,
        sample_rate_hz: float = 1000.0,
        composed: bool = False,
        fork_nodes: bool = True,
    ) -> None:
        if scenario not in PIPELINES:
            msg = f'unknown scenario {scenario!r}'
            raise BenchError(msg)
        boxes = [source or SOURCES[scenario], *PIPELINES[scenario][1:]]
        unknown = [name for name in external if name not in boxes]
        if unknown:
            msg = f'--external {",".join(unknown)}: not a node of the {scenario} bench (its nodes: {", ".join(boxes)})'
            raise BenchError(msg)
        if external and total_frames <= 0:
            msg = 'an outside node is checked against the run: give the runner total_frames'
            raise BenchError(msg)
        self.scenario = scenario
        self.source = source or SOURCES[scenario]  # the player stands in for it in a replay
        self.overrides = overrides
        self.bag = bag
        self.bag_storage = bag_storage
        self.config_json = config_json
        self.domain_id = domain_id if domain_id is not None else random.randint(1, 100)
        # every node of this run gets it; its harvester's latched law carries it, so that a
        # node of another run on this domain (a second bench, a leftover) is refused by name
        self.run_token = secrets.token_hex(4)
        self.log_dir = log_dir or Path(tempfile.mkdtemp(prefix='piezo_bench_'))
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.window = window
        self.progress = progress
        self.total_frames = total_frames
        self.programs = programs or {}  # a node started by another program than its module (a test's)
        self.profile_dir = profile_dir  # every node writes a cProfile of its run here
        self.external = tuple(external)  # nodes of the user's own, started outside the runner
        self.live = live  # the live_view node's parameters (host, port, ...), None: no live view
        self.frame_size = frame_size  # with sample_rate_hz and total_frames: what an outside node's frames must be
        self.sample_rate_hz = sample_rate_hz
        # the bench's nodes as components of one process (`piezo_bench.nodes.composed`); the
        # observers, outside nodes and nodes with programs of their own stay apart
        self.composed = composed
        # an interface circuit on the leads publishes its topics (the recorder credits them)
        self.with_circuit = overrides.get('harvester', {}).get('circuit', 'resistive') != 'resistive'
        self.nodes: list[NodeProcess] = []
        # the node processes forked from one preloaded interpreter (`forkserver`), not each
        # started by its command: the same processes, without each one's interpreter start-up
        self.fork_nodes = fork_nodes
        self._server: ForkServer | None = None
        self.fork_server_pid: int | None = None  # its PID, once started
        self.started_at: float | None = None  # when the source got the go signal
        self._observers_lost: list[str] = []  # observer nodes that ended before the run did
        self._stop_signal: int | None = None

    # ---------------------------------------------------------------------------------------
    def _node_list(self) -> list[str]:
        """Every node of this bench, upstream first, the external ones included."""
        names = [self.source, *PIPELINES[self.scenario][1:]]
        if self.bag is not None:
            names.append('recorder')
        if self.live is not None and self.bag is None:  # a recorder serves the view itself
            names.append('live_view')
        return names

    def _parameters(self, name: str) -> dict[str, Any]:
        """The ``-p`` parameters of a node on top of the scenario's parameters file."""
        # fast_exit: a node skips the interpreter's finalization once everything is closed
        params: dict[str, Any] = {
            'use_sim_time': True,
            'window': self.window,
            'fast_exit': True,
            'run': self.run_token,
        }
        if self.profile_dir is not None:
            params['profile_dir'] = str(self.profile_dir.resolve())
        if name == self.source:
            params['sinks'] = ['efficiency_monitor'] + (['recorder'] if self.bag is not None else [])
        if name == 'quarter_car':
            params['publish_car_state'] = self.bag is not None
        if name == 'live_view':
            params.update(self._live_view_parameters())
        if name == 'recorder':
            assert self.bag is not None
            params.update(
                {
                    'bag_path': str(self.bag),
                    'storage': self.bag_storage,
                    'wait_for_config': True,  # this runner publishes it (`BenchGraph`)
                    'credit_topics': list(frame_topics_of(PIPELINES[self.scenario], circuit=self.with_circuit)),
                }
            )
            if self.live is not None:  # from the frames it takes for the bag: no more readers
                params['live'] = True
                params.update({f'live.{key}': value for key, value in self._live_view_parameters().items()})
        params.update(self.overrides.get(name, {}))
        return params

    def _live_view_parameters(self) -> dict[str, Any]:
        params: dict[str, Any] = {'topics': [*DEFAULT_TOPICS, *CIRCUIT_TOPICS]} if self.with_circuit else {}
        return params | (self.live or {})  # with a circuit its storage too

    def external_arguments(self, name: str) -> list[str]:
        """The ROS arguments an outside node needs to take ``name``'s place: its node name, the
        scenario's parameters file, sim time and this run's parameters of ``name``."""
        params = {'use_sim_time': True, **self.overrides.get(name, {})}
        args = [
            '--ros-args',
            '-r',
            f'__node:={name}',
            '--params-file',
            str(share_file('config', f'{self.scenario}.yaml')),
        ]
        for key, value in params.items():
            args += ['-p', f'{key}:={param_text(value)}']
        return args

    def external_command(self, name: str) -> str:
        """The whole command line for an outside node ``name``, with this run's domain, to print."""
        env = f'ROS_DOMAIN_ID={self.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'
        return f'{env} YOUR_NODE {shlex.join(self.external_arguments(name))}'

    def external_ports(self, name: str) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """What an outside node ``name`` must do here, by the contract: the frame topics it
        publishes and the latched ones, each read by another node of this bench, and the
        frame topics it reads that this bench publishes."""
        # the player stands in for the scenario's source and publishes what it would (the
        # contract lists it with both source topics)
        bench = [SOURCES[self.scenario] if n == 'player' else n for n in self._node_list()]
        name = SOURCES[self.scenario] if name == 'player' else name
        others = [n for n in bench if n != name]
        published, read = ports_of(name, bench)
        frames, latched, inputs = [], [], []
        for topic in TOPICS.values():
            if topic.circuit_only and not self.with_circuit:
                continue
            read_here = any(n in topic.readers for n in others)
            if topic.name in published and read_here and topic.qos in ('frame', 'latched'):
                (frames if topic.is_frame else latched).append(topic.name)
            if topic.name in read and topic.is_frame and any(n in topic.publishers for n in others):
                inputs.append(topic.name)
        return tuple(frames), tuple(latched), tuple(inputs)

    def _environment(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.setdefault('ROS_LOG_DIR', str(self.log_dir / 'ros'))
        env.setdefault('HOME', str(self.log_dir))
        env['PYTHONUNBUFFERED'] = '1'
        env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
        profile = config_dir() / 'fastdds_bench.xml'
        if profile.is_file():
            env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(profile))
        return env

    def _commands(self) -> list[NodeProcess]:
        params_file = share_file('config', f'{self.scenario}.yaml')
        started = [name for name in self._node_list() if name not in self.external]
        hosted = [n for n in started if n not in self.programs and n not in OBSERVERS] if self.composed else []
        out = []
        if hosted:
            own = write_parameters_file(
                self.log_dir / 'composed_parameters.yaml', {name: self._parameters(name) for name in hosted}
            )
            command = composed_command(hosted, [params_file, own])
            out.append(NodeProcess('composed', command, self.log_dir / 'composed.log', tuple(hosted)))
        for name in started:
            if name in hosted:
                continue
            command = node_command(name, params_file, self._parameters(name), self.programs.get(name))
            out.append(NodeProcess(name, command, self.log_dir / f'{name}.log'))
        return out

    def _fork_server(self, env: dict[str, str]) -> ForkServer | None:
        """The preloaded interpreter the node processes are forked from (`forkserver`), when
        several of them run a node module of this package; none to start one process."""
        modules = [node.module for node in self.nodes if node.module is not None]
        if not self.fork_nodes or len(modules) < 2:
            return None
        self._server = ForkServer(sorted(set(modules)), env, self.log_dir / 'forkserver.log')
        self.fork_server_pid = self._server.process.pid
        return self._server

    def _hosted(self) -> list[str]:
        """Every node the started processes run, in the processes' order."""
        return [name for process in self.nodes for name in process.hosts]

    # ---------------------------------------------------------------------------------------
    def run(self) -> RunOutcome:
        """Start, run and stop the bench; raise `BenchError` naming a node that failed.

        SIGINT and SIGTERM (in the main thread) stop it: every node we started is stopped,
        then `KeyboardInterrupt` is raised from the runner's own loop, not from wherever the
        signal happened to land.
        """
        with self._stop_on_signals():
            return self._run()

    @contextmanager
    def _stop_on_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _request_stop(self, signum: int, _frame: object) -> None:
        self._stop_signal = signum

    def request_stop(self) -> None:
        """Stop a run going on in another thread, as SIGINT would: every node stopped, then
        `KeyboardInterrupt` from `run`."""
        self._stop_signal = signal.SIGINT

    def _check_stop(self) -> None:
        if self._stop_signal is not None:
            raise KeyboardInterrupt

    def _spin(self, monitor: BenchGraph) -> None:
        monitor.spin(0.05)
        self._check_stop()

    def _run(self) -> RunOutcome:
        started = time.monotonic()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.profile_dir is not None:
            try:
                self.profile_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                msg = f'profile folder {self.profile_dir}: {exc.strerror or exc}'
                raise BenchError(msg) from None
        env = self._environment()
        self.nodes = self._commands()
        monitor: BenchGraph | None = None
        try:
            server = self._fork_server(env)
            for node in self.nodes:
                try:
                    node.start(env, server)
                except OSError as exc:
                    raise BenchError(f'cannot start {node.label}: {exc}') from None
                self._check_stop()
            from .graph import BenchGraph

            monitor = BenchGraph(self.domain_id, self.config_json, env)
            self._check_externals(monitor)
            self._wait_ready(monitor, started)
            cpu_at_go = {node.name: node.cpu_seconds() for node in self.nodes}
            go = time.monotonic()
            self.started_at = go
            monitor.start()
            report = self._watch(monitor)
            self._wait_recorder(monitor)
            run_wall = time.monotonic() - go
            node_cpu = {node.name: _difference(node.cpu_seconds(), cpu_at_go[node.name]) for node in self.nodes}
        except BaseException:
            self.stop_all()
            if monitor is not None:
                monitor.close()
            raise
        codes = self.stop_all()
        monitor.close()
        # a node ended by its teardown watchdog had finished its work and closed what it
        # writes before the watchdog was armed: the run stands, the user is told
        hung = [name for name, code in codes.items() if code == -signal.SIGALRM]
        warnings = [
            f'{self._node(name).label} hung in its DDS teardown after finishing; its watchdog ended it '
            f'(stacks in {self._node(name).log_path})'
            for name in hung
        ]
        failed = {name: code for name, code in codes.items() if code not in (0, None) and name not in hung}
        warnings += [
            _with_tail(
                f'node {name} ({"exited with status " + str(failed.get(name)) if name in failed else "ended"}) '
                'stopped watching; the run does not depend on it',
                self._node(name).log_tail(),
            )
            for name in OBSERVERS
            if name in failed or name in self._observers_lost
        ]
        bad = {name: code for name, code in failed.items() if name not in OBSERVERS}
        if bad:
            name, code = next(iter(bad.items()))
            node = self._node(name)
            msg = _with_tail(f'{node.label} exited with status {code} at shutdown', node.log_tail())
            raise BenchError(msg)
        return RunOutcome(
            report=report,
            run_wall_s=run_wall,
            startup_s=go - started,
            total_wall_s=time.monotonic() - started,
            exit_codes=codes,
            log_dir=self.log_dir,
            node_cpu_s=node_cpu,
            warnings=warnings,
        )

    def _node(self, name: str) -> NodeProcess:
        return next(n for n in self.nodes if n.name == name)

    def _check_alive(self) -> None:
        for node in self.nodes:
            code = node.exit_code()
            if code is not None and node.name in OBSERVERS and self.started_at is not None:
                # once the run goes nothing depends on it (one that cannot start fails the run)
                if node.name not in self._observers_lost:
                    self._observers_lost.append(node.name)
                continue
            if code is not None:
                msg = _with_tail(f'{node.label} (pid {node.pid}) exited with status {code}', node.log_tail())
                raise BenchError(msg)
        if self._server is not None and self._server.ended:  # nobody would see a node end
            server = self._server.process
            msg = f'the node fork server (pid {server.pid}) ended with status {server.poll()} while the nodes ran'
            raise BenchError(_with_tail(msg, _last_line(self._server.log_path)))

    def _check_externals(self, monitor: BenchGraph) -> None:
        """Hold every frame an outside node publishes to the contract, from its first one."""
        for name in self.external:
            for topic in self.external_ports(name)[0]:
                check = FrameCheck(topic, self.frame_size, 1.0 / self.sample_rate_hz, self.total_frames)
                monitor.check_frames(name, topic, check, self.window)

    def _spin_checked(self, monitor: BenchGraph) -> None:
        """Spin; a node that died or an outside node's broken frame ends the run. A broken frame
        can make a node downstream fail first: the frame that did it is named, not the node."""
        self._spin(monitor)
        try:
            self._check_alive()
        except BenchError:
            for _ in range(6):  # what the frame flow still holds
                if monitor.violation is not None:
                    break
                self._spin(monitor)
            if monitor.violation is None:
                raise
        if monitor.violation is not None:
            raise BenchError(monitor.violation)

    def _wait_ready(self, monitor: BenchGraph, started: float) -> None:
        names = self._hosted()
        while True:
            self._spin_checked(monitor)
            missing_external = {name: monitor.missing_ports(name, *self.external_ports(name)) for name in self.external}
            if all(monitor.ready.get(name) for name in names) and not any(missing_external.values()):
                return
            waited = time.monotonic() - started
            absent = [name for name, missing in missing_external.items() if missing]
            if absent and waited > self.timeout_s:
                name = absent[0]
                msg = (
                    f'external node {name} did not appear on ROS domain {self.domain_id} within '
                    f'{self.timeout_s:.0f} s: {"; ".join(missing_external[name])}'
                )
                raise BenchError(msg)
            if waited > self.startup_timeout_s:
                missing = [name for name in names if not monitor.ready.get(name)]
                msg = f'nodes not ready after {self.startup_timeout_s:.0f} s: {", ".join(missing)}'
                raise BenchError(msg)

    def _watch(self, monitor: BenchGraph) -> dict[str, Any]:
        # an outside node's progress is its last checked frame; one that sends no frames is not watched
        watched = {name for name in self._hosted() if name not in OBSERVERS}
        watched |= {n for n in self.external if self.external_ports(n)[0]}
        names = [name for name in self._node_list() if name in watched]
        last_change = time.monotonic()
        last_seen: dict[str, int] = {}
        while monitor.report is None:
            self._spin_checked(monitor)
            now = time.monotonic()
            current = {name: monitor.sequence.get(name, -1) for name in names}
            if current != last_seen:
                last_seen = current
                last_change = now
                if self.progress is not None and self.total_frames:
                    done = monitor.sequence.get('efficiency_monitor', -1) + 1
                    self.progress(done / self.total_frames)
            elif now - last_change > self.timeout_s:
                stalled = min(current.values())
                culprit = next(name for name in names if current[name] == stalled)
                msg = (
                    f'node {culprit} stopped consuming frames: no progress for {self.timeout_s:.0f} s '
                    f'(last frame per node: {", ".join(f"{k} {v}" for k, v in current.items())})'
                )
                raise BenchError(msg)
        if self.progress is not None:
            self.progress(1.0)
        return monitor.report

    def _wait_recorder(self, monitor: BenchGraph) -> None:
        if self.bag is None or not self.total_frames:
            return
        deadline = time.monotonic() + self.timeout_s
        while monitor.sequence.get('recorder', -1) < self.total_frames - 1:
            self._spin_checked(monitor)
            if time.monotonic() > deadline:
                msg = f'node recorder did not record every frame within {self.timeout_s:.0f} s'
                raise BenchError(msg)

    def stop_all(self) -> dict[str, int | None]:
        """SIGINT every node we started (sources first, recorder last) and reap them."""
        codes: dict[str, int | None] = {}
        for node in self.nodes:
            node.interrupt()
        for node in self.nodes:
            codes[node.name] = node.stop()
        if self._server is not None:
            self._server.close()
            self._server = None
        return codes


def _last_line(path: Path) -> str:
    lines = log_lines(path)
    return lines[-1] if lines else ''


def _with_tail(head: str, tail: str) -> str:
    """``head: tail`` on one line where the node said why in one line of its own, else the
    last lines of its log under ``head``."""
    if not tail:
        return head
    return f'{head}: {tail}' if '\n' not in tail else f'{head}:\n{tail}'


def _difference(end: float | None, start: float | None) -> float | None:
    return None if end is None or start is None else end - start
