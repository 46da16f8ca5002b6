"""The node bench: start every node as its own process, run, watch, collect, stop.

The runner starts the node executables in a private ROS domain (localhost discovery only),
with the scenario's YAML file and ``-p`` overrides, waits until every node reports that its
inputs and outputs are matched, gives the source the go signal, and then watches: a node
that exits, or a frame flow that stops for ``timeout_s``, ends the run with the culprit
named. The efficiency monitor's final report ends it normally; every node then gets
SIGINT (the recorder closes its bag) and the runner returns the report.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from ..frames import CREDIT_WINDOW_FRAMES
from ..share import config_dir, share_file

__all__ = ['BenchError', 'BenchRunner', 'NodeProcess', 'node_command']

#: Nodes of each scenario, upstream first (the order names the culprit of a stall).
PIPELINES: dict[str, tuple[str, ...]] = {
    'road': ('road_generator', 'quarter_car', 'transducer', 'harvester', 'daq', 'efficiency_monitor'),
    'utm': ('utm', 'transducer', 'harvester', 'daq', 'efficiency_monitor'),
}
SOURCES = {'road': 'road_generator', 'utm': 'utm'}
#: Frame topics each scenario produces (the recorder's credit waits for all of them).
FRAME_TOPICS: dict[str, tuple[str, ...]] = {
    'road': (
        '/road/height',
        '/stack/force',
        '/car/state',
        '/stack/motion',
        '/stack/voltage',
        '/stack/energy',
        '/load/current',
        '/daq/measured',
    ),
    'utm': ('/stack/force', '/stack/motion', '/stack/voltage', '/stack/energy', '/load/current', '/daq/measured'),
}


class BenchError(RuntimeError):
    """The run failed: a node died or stalled, or never became ready. The message names it."""


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return str(value)


def node_command(name: str, params_file: Path | None, overrides: dict[str, Any]) -> list[str]:
    """How a node is started here: this interpreter, the node module, its ROS arguments."""
    cmd = [sys.executable, '-m', f'piezo_bench.nodes.{name}', '--ros-args']
    if params_file is not None:
        cmd += ['--params-file', str(params_file)]
    for key, value in overrides.items():
        cmd += ['-p', f'{key}:={_param_text(value)}']
    return cmd


@dataclass
class NodeProcess:
    """One started node: its process and its log file."""

    name: str
    command: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)
    _interrupted: bool = field(default=False, repr=False)

    def start(self, env: dict[str, str]) -> None:
        self._log = self.log_path.open('wb')
        self.process = subprocess.Popen(
            self.command, env=env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def exit_code(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def cpu_seconds(self) -> float | None:
        """User plus system CPU time the node has used so far (from /proc; ``None`` without it)."""
        if self.process is None:
            return None
        try:
            fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def log_tail(self, lines: int = 6) -> str:
        """What the node said of its end: its own ``NAME: error: ...`` line if it wrote one
        (a node that stops itself does, and rclpy then logs the exception's traceback after
        it), else the last ``lines`` lines of its log."""
        try:
            text = self.log_path.read_text(errors='replace').strip().splitlines()
        except OSError:
            return ''
        useful = [line for line in text if 'RTPS_TRANSPORT_SHM' not in line]
        own_words = [line for line in useful if ': error: ' in line]
        return own_words[-1] if own_words else '\n'.join(useful[-lines:])

    def interrupt(self) -> None:
        """Send SIGINT once (the node shuts down cleanly)."""
        if self.process is not None and self.process.poll() is None and not self._interrupted:
            self._interrupted = True
            with contextlib.suppress(ProcessLookupError):
                self.process.send_signal(signal.SIGINT)

    def stop(self, grace_s: float = 10.0) -> int | None:
        """SIGINT (once), then SIGTERM, then SIGKILL: only this process, by its PID."""
        if self.process is None:
            return None
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.process.poll() is not None:
                break
            if sig == signal.SIGINT:
                self.interrupt()
            else:
                try:
                    self.process.send_signal(sig)
                except ProcessLookupError:
                    break
            try:
                self.process.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        if self._log is not None:
            self._log.close()
        return self.process.poll()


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
    ) -> None:
        if scenario not in PIPELINES:
            msg = f'unknown scenario {scenario!r}'
            raise BenchError(msg)
        self.scenario = scenario
        self.source = source or SOURCES[scenario]  # the player stands in for it in a replay
        self.overrides = overrides
        self.bag = bag
        self.bag_storage = bag_storage
        self.config_json = config_json
        self.domain_id = domain_id if domain_id is not None else random.randint(1, 100)
        self.log_dir = log_dir or Path(tempfile.mkdtemp(prefix='piezo_bench_'))
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.window = window
        self.progress = progress
        self.total_frames = total_frames
        self.nodes: list[NodeProcess] = []
        self.started_at: float | None = None  # when the source got the go signal
        self._stop_signal: int | None = None

    # ---------------------------------------------------------------------------------------
    def _node_list(self) -> list[str]:
        names = [self.source, *PIPELINES[self.scenario][1:]]
        if self.bag is not None:
            names.append('recorder')
        return names

    def _environment(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.setdefault('ROS_LOG_DIR', str(self.log_dir / 'ros'))
        env.setdefault('HOME', str(self.log_dir))
        env['PYTHONUNBUFFERED'] = '1'
        env['PIEZO_BENCH_FAST_EXIT'] = '1'  # nodes skip interpreter finalization once closed
        env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
        profile = config_dir() / 'fastdds_bench.xml'
        if profile.is_file():
            env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(profile))
        return env

    def _commands(self) -> list[NodeProcess]:
        params_file = share_file('config', f'{self.scenario}.yaml')
        sinks = ['efficiency_monitor'] + (['recorder'] if self.bag is not None else [])
        out = []
        for name in self._node_list():
            params: dict[str, Any] = {'use_sim_time': True, 'window': self.window}
            if name == self.source:
                params['sinks'] = sinks
            if name == 'quarter_car':
                params['publish_car_state'] = self.bag is not None
            if name == 'recorder':
                assert self.bag is not None
                params.update(
                    {
                        'bag_path': str(self.bag),
                        'storage': self.bag_storage,
                        'credit_topics': list(FRAME_TOPICS[self.scenario]),
                    }
                )
            params.update(self.overrides.get(name, {}))
            out.append(NodeProcess(name, node_command(name, params_file, params), self.log_dir / f'{name}.log'))
        return out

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

    def _check_stop(self) -> None:
        if self._stop_signal is not None:
            raise KeyboardInterrupt

    def _spin(self, monitor: _GraphMonitor) -> None:
        monitor.spin(0.05)
        self._check_stop()

    def _run(self) -> RunOutcome:
        started = time.monotonic()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        env = self._environment()
        self.nodes = self._commands()
        monitor: _GraphMonitor | None = None
        try:
            for node in self.nodes:
                node.start(env)
                self._check_stop()
            monitor = _GraphMonitor(self.domain_id, self.config_json, env.get('FASTRTPS_DEFAULT_PROFILES_FILE'))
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
            f'node {name} hung in its DDS teardown after finishing; its watchdog ended it '
            f'(stacks in {self._node(name).log_path})'
            for name in hung
        ]
        bad = {name: code for name, code in codes.items() if code not in (0, None) and name not in hung}
        if bad:
            name, code = next(iter(bad.items()))
            msg = f'node {name} exited with status {code} at shutdown:\n{self._node(name).log_tail()}'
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
            if code is not None:
                tail = node.log_tail()
                msg = f'node {node.name} (pid {node.pid}) exited with status {code}' + (f':\n{tail}' if tail else '')
                raise BenchError(msg)

    def _wait_ready(self, monitor: _GraphMonitor, started: float) -> None:
        names = [n.name for n in self.nodes]
        while True:
            self._spin(monitor)
            self._check_alive()
            if all(monitor.ready.get(name) for name in names):
                return
            if time.monotonic() - started > self.startup_timeout_s:
                missing = [name for name in names if not monitor.ready.get(name)]
                msg = f'nodes not ready after {self.startup_timeout_s:.0f} s: {", ".join(missing)}'
                raise BenchError(msg)

    def _watch(self, monitor: _GraphMonitor) -> dict[str, Any]:
        names = [n.name for n in self.nodes]
        last_change = time.monotonic()
        last_seen: dict[str, int] = {}
        while monitor.report is None:
            self._spin(monitor)
            self._check_alive()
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

    def _wait_recorder(self, monitor: _GraphMonitor) -> None:
        if self.bag is None or not self.total_frames:
            return
        deadline = time.monotonic() + self.timeout_s
        while monitor.sequence.get('recorder', -1) < self.total_frames - 1:
            self._spin(monitor)
            self._check_alive()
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
        return codes


def _difference(end: float | None, start: float | None) -> float | None:
    return None if end is None or start is None else end - start


class _GraphMonitor:
    """The runner's own ROS node: heartbeats (liveness, last frame per node), the go signal,
    the final report. It does not read the per-frame credits: every message it takes costs."""

    def __init__(self, domain_id: int, config_json: str, fastdds_profile: str | None) -> None:
        import rclpy
        from diagnostic_msgs.msg import KeyValue
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Bool, String

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        if fastdds_profile:
            os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', fastdds_profile)
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('piezo_bench_runner', context=self.context)
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        events = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=ReliabilityPolicy.RELIABLE)
        self.ready: dict[str, bool] = {}
        self.sequence: dict[str, int] = {}
        self.report: dict[str, Any] | None = None
        self.node.create_subscription(KeyValue, '/bench/heartbeat', self._on_heartbeat, events)
        self.node.create_subscription(String, '/efficiency/report', self._on_report, latched)
        self._start_pub = self.node.create_publisher(Bool, '/bench/start', latched)
        self._config_pub = self.node.create_publisher(String, '/bench/config', latched)
        self._config_pub.publish(String(data=config_json))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._bool = Bool

    def _on_heartbeat(self, msg: Any) -> None:
        ready, _, seq = msg.value.partition(' ')
        self.ready[msg.key] = ready == '1'
        with contextlib.suppress(ValueError):
            self.sequence[msg.key] = max(self.sequence.get(msg.key, -1), int(seq))

    def _on_report(self, msg: Any) -> None:
        self.report = json.loads(msg.data)

    def start(self) -> None:
        self._start_pub.publish(self._bool(data=True))

    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
