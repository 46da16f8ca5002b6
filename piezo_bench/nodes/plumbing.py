"""What every bench node shares: topics, QoS, frame I/O, parameters, readiness and main().

Frame topics are reliable and transient-local with a history of at least twice the credit
window, so no frame is ever dropped and a reader that matches late still gets every frame
the source was allowed to send.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
import types
import typing
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from ..core import ParameterError
from ..frames import CREDIT_WINDOW_FRAMES, Frame, decode_cdr, encode_cdr

__all__ = [
    'FRAME_TOPICS',
    'TOPICS',
    'BenchNode',
    'NodeStartupError',
    'declare_dataclass',
    'frame_qos',
    'latched_qos',
    'run_node',
]

#: Every topic of the bench: name -> (message type name, channels with SI units, meaning).
TOPICS: dict[str, tuple[str, tuple[str, ...], str]] = {
    '/road/height': ('std_msgs/msg/Float64MultiArray', ('road_height_m', 'road_rate_m_per_s'), "road profile x0, x0'"),
    '/stack/force': ('std_msgs/msg/Float64MultiArray', ('force_N',), 'force on the stack F (UTM or strut)'),
    '/stack/motion': (
        'std_msgs/msg/Float64MultiArray',
        ('displacement_m', 'velocity_m_per_s', 'residual_force_N'),
        "stack compression x, its rate x', and f_r = T v_t - (T^2/C) x",
    ),
    '/stack/law': (
        'std_msgs/msg/Float64MultiArray',
        ('mass_kg', 'damping_n_s_per_m', 'stiffness_n_per_m'),
        "the stack's mechanical port law m, b, k + T^2/C (one sample, latched)",
    ),
    '/stack/voltage': ('std_msgs/msg/Float64MultiArray', ('voltage_V',), 'terminal voltage v_p'),
    '/stack/energy': (
        'std_msgs/msg/Float64MultiArray',
        ('mechanical_J', 'electrical_J', 'damping_J', 'hysteresis_J', 'stored_J', 'p_mec_W'),
        "exact energy of each step into / out of the stack, stored energy, F x'",
    ),
    '/load/current': (
        'std_msgs/msg/Float64MultiArray',
        ('current_A', 'power_W', 'energy_J'),
        'load current i_p, harvested power and energy',
    ),
    '/car/state': (
        'std_msgs/msg/Float64MultiArray',
        ('unsprung_displacement_m', 'sprung_displacement_m'),
        'quarter car displacements x1, x2',
    ),
    '/daq/measured': (
        'std_msgs/msg/Float64MultiArray',
        ('force_N', 'displacement_m', 'velocity_m_per_s', 'voltage_V', 'current_A', 'sense_voltage_V'),
        'signals as the DAQ measures them',
    ),
    '/load/law': ('std_msgs/msg/Float64', (), "the load's port law i_p = G v_p: G [S] (latched)"),
    '/efficiency': ('diagnostic_msgs/msg/DiagnosticArray', (), 'live efficiency figures'),
    '/efficiency/report': ('std_msgs/msg/String', (), 'final report, JSON (latched)'),
    '/bench/config': ('std_msgs/msg/String', (), "the run's configuration, JSON (latched)"),
    '/bench/start': ('std_msgs/msg/Bool', (), "the runner's go signal (latched)"),
    '/bench/end': ('std_msgs/msg/UInt64', (), 'number of frames of the run, from the source (latched)'),
    '/bench/credit': ('diagnostic_msgs/msg/KeyValue', (), 'a sink has finished frame N: key node, value N'),
    '/bench/heartbeat': ('diagnostic_msgs/msg/KeyValue', (), 'node liveness: key node, value "ready last_seq"'),
    '/clock': ('rosgraph_msgs/msg/Clock', (), 'sim time, from the source'),
}

#: Topics that carry a frame for every sequence number (``/stack/law`` is one latched sample).
FRAME_TOPICS = tuple(
    name for name, (kind, _, _) in TOPICS.items() if kind.endswith('Float64MultiArray') and name != '/stack/law'
)


def frame_qos(window: int) -> QoSProfile:
    """Reliable, transient-local, history of at least twice the credit window."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(2 * window, 8),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def latched_qos() -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def event_qos() -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=64,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class NodeStartupError(RuntimeError):
    """A node cannot start: bad parameters or configuration. Exits with status 2."""


_UNITS = (
    ('_n_s_per_m', 'N s/m'),
    ('_n_per_m', 'N/m'),
    ('_n_per_v', 'N/V'),
    ('_m_per_s', 'm/s'),
    ('_cycles_per_m', 'cycles/m'),
    ('_kg', 'kg'),
    ('_hz', 'Hz'),
    ('_ohm', 'Ohm'),
    ('_kohm', 'kOhm'),
    ('_m3', 'm^3'),
    ('_f', 'F'),
    ('_v', 'V'),
    ('_n', 'N'),
    ('_m', 'm'),
    ('_s', 's'),
)


def _unit(name: str) -> str:
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return '-'


def _base_type(annotation: Any) -> tuple[type, bool]:
    """(scalar type, optional) of a resolved dataclass field annotation."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _base_type(args[0])[0], True
    if origin is tuple:
        return tuple, False
    return annotation, False


def _declare_parameter(node: Node, name: str, value: Any, description: str, bounds: tuple[float, float] | None) -> Any:
    """Declare one read-only parameter (range from ``bounds`` for a float or int); its value."""
    descriptor = ParameterDescriptor(description=description, read_only=True)
    if bounds is not None and isinstance(value, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1])]
    elif bounds is not None and isinstance(value, int) and not isinstance(value, bool):
        descriptor.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]), step=1)]
    try:
        return node.declare_parameter(name, value, descriptor).value
    except Exception as exc:  # rclpy raises several types for a wrong type or range
        msg = f'parameter {name}: {exc}'
        raise NodeStartupError(msg) from exc


def declare_dataclass(
    node: Node, cls: type, prefix: str = '', ranges: dict[str, tuple[float, float]] | None = None
) -> Any:
    """Declare one read-only parameter per field of the frozen dataclass ``cls`` and build it.

    Nested dataclasses become ``prefix.field.sub`` parameters; ``tuple[float, ...]`` fields are
    DOUBLE_ARRAY parameters; an optional float is 0.0 when unset. The dataclass validates the
    values: a bad one raises `NodeStartupError` naming the parameter.
    """
    assert is_dataclass(cls)
    defaults = cls()
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for item in fields(cls):
        name = f'{prefix}{item.name}'
        default = getattr(defaults, item.name)
        if is_dataclass(default):
            kwargs[item.name] = declare_dataclass(node, type(default), f'{name}.', ranges)
            continue
        kind, optional = _base_type(hints[item.name])
        description = f'{item.name.replace("_", " ")} [{_unit(item.name)}]' + (' (0 = unset)' if optional else '')
        if kind is tuple:
            value = [float(v) for v in default]
        elif optional:
            value = 0.0 if default is None else float(default)
        elif kind is float:
            value = float(default)
        else:
            value = default
        declared = _declare_parameter(node, name, value, description, (ranges or {}).get(item.name))
        if kind is tuple:
            declared = tuple(float(v) for v in declared)
        elif optional and declared == 0.0:
            declared = None
        kwargs[item.name] = declared
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        msg = f'invalid parameter in {prefix.rstrip(".") or cls.__name__}: {exc}'
        raise NodeStartupError(msg) from exc


class BenchNode(Node):
    """A node of the bench: frame I/O, readiness, heartbeat and credit window.

    Subclasses add their subscriptions with `subscribe_frames` and publishers with
    `frame_publisher`; `ready` is true once every input has a publisher, which the runner
    waits for before it lets the source start.
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.window = int(self._declare('window', CREDIT_WINDOW_FRAMES, 'credit window: frames in flight', (1, 1000)))
        self.heartbeat_s = float(self._declare('heartbeat_s', 0.25, 'heartbeat period, wall clock [s]', (0.01, 10.0)))
        self.poll_period_s = float(
            self._declare('poll_period_s', 0.02, 'how often polled inputs are taken, wall clock [s]', (1e-4, 1.0))
        )
        self._polled: list[Any] = []  # subscriptions no executor sees: see subscribe_serialized
        self.exit_code = 0
        self.last_sequence = -1
        self._inputs: list[Any] = []
        self._outputs: list[Any] = []
        self._heartbeat_pub = self.create_publisher(KeyValue, '/bench/heartbeat', event_qos())
        self._credit_pub: Any = None  # sinks only: see enable_credits
        self._credit_every = max(1, self.window // 4)
        self._credit_sent = -1
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_seen = False
        self._last_beat = -1e9
        self._heartbeat_timer = self.create_timer(min(0.02, self.heartbeat_s), self._beat, clock=self._wall_clock)

    def _declare(self, name: str, default: Any, description: str, bounds: tuple[float, float] | None = None) -> Any:
        return _declare_parameter(self, name, default, description, bounds)

    # frames -------------------------------------------------------------------------------
    def frame_publisher(self, topic: str) -> Any:
        pub = self.create_publisher(Float64MultiArray, topic, frame_qos(self.window))
        self._outputs.append(pub)
        return pub

    # credits (sinks only) ----------------------------------------------------------------
    def enable_credits(self) -> None:
        """Make this node a sink: it will report finished frames on ``/bench/credit``."""
        self._credit_pub = self.create_publisher(KeyValue, '/bench/credit', event_qos())

    def send_credit(self, finished: int) -> None:
        """Tell the source that every frame up to ``finished`` is done here.

        Sent every quarter window, not every frame: a credit costs a publish here and a
        take at the source, and the stride costs the source at most that much of its lead.
        The last frame needs no credit (nothing waits for it).
        """
        assert self._credit_pub is not None, 'enable_credits() first'
        if finished - self._credit_sent >= self._credit_every:
            self._credit_sent = finished
            self._credit_pub.publish(KeyValue(key=self.get_name(), value=str(finished)))

    def publish_frame(self, publisher: Any, frame: Frame) -> None:
        # serialized directly: a third less CPU per message than building the Python message
        publisher.publish(encode_cdr(frame))

    def subscribe_frames(self, topic: str, callback: Callable[[Frame], None], *, polled: bool = False) -> Any:
        """Frames of ``topic`` to ``callback``; ``polled``: see `subscribe_serialized`."""

        def on_message(raw: bytes) -> None:
            callback(decode_cdr(raw))

        sub = self.subscribe_serialized(Float64MultiArray, topic, on_message, frame_qos(self.window), polled=polled)
        self._inputs.append(sub)
        return sub

    def subscribe_serialized(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[bytes], None],
        qos: QoSProfile | int,
        *,
        polled: bool = False,
    ) -> Any:
        """A subscription that hands ``callback`` the serialized message.

        An event-driven one wakes this process for every message. A *polled* one is kept
        from the executor: its messages wait in the middleware until `take_polled` takes
        them all, every ``poll_period_s`` and before each event-driven frame. Inputs that
        no loop waits on are polled: a node that wakes once for several frames pays the
        per-wake-up price (cold caches, a context switch on a shared core) once for them
        all. Must be called before the node is added to its executor.
        """
        if not polled:
            return self.create_subscription(msg_type, topic, self._taking_polled_first(callback), qos, raw=True)
        sub = self.create_subscription(msg_type, topic, callback, qos, raw=True)
        # rclpy's executors learn a node's subscriptions from this list when the node is
        # added; one that is not on it never gets a new-message callback (checked in
        # test_plumbing). Its QoS event handlers stay with the node; destroy_node ends both.
        self._subscriptions.remove(sub)
        if not self._polled:  # the first one: one timer takes them all
            self.create_timer(self.poll_period_s, self.take_polled, clock=self._wall_clock)
        self._polled.append(sub)
        return sub

    def _taking_polled_first(self, callback: Callable[[bytes], None]) -> Callable[[bytes], None]:
        def on_message(raw: bytes) -> None:
            if self._polled:
                self.take_polled()  # e.g. the quarter car's road frames, before its motion frame
            callback(raw)

        return on_message

    def take_polled(self) -> None:
        """Take every message waiting on the polled subscriptions and handle it."""
        for sub in self._polled:
            handle = sub.handle
            while True:
                with handle:
                    taken = handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                sub.callback(taken[0])

    def destroy_node(self) -> None:
        for sub in self._polled:  # what Node.destroy_subscription does for one on its list
            for handler in sub.event_handlers:
                self.remove_waitable(handler)
            sub.destroy()
        self._polled.clear()
        super().destroy_node()

    @property
    def ready(self) -> bool:
        """Every input sees a publisher. (Outputs need no reader: frame topics keep a
        transient-local history deeper than the credit window, so a late reader misses nothing.)"""
        return all(s.get_publisher_count() > 0 for s in self._inputs)

    def _beat(self) -> None:
        # every 20 ms while matching (the runner starts as soon as all are ready), then every
        # heartbeat_s (the period is changed in place: a timer created in a callback is not
        # seen by the EventsExecutor)
        now = time.monotonic()
        ready = self._ready_seen or self.ready
        if ready and now - self._last_beat < self.heartbeat_s:
            return
        if ready and not self._ready_seen:
            self._heartbeat_timer.timer_period_ns = int(self.heartbeat_s * 1e9)  # slow down once ready
        self._ready_seen = ready
        self.beat_now()

    def beat_now(self) -> None:
        """Publish the heartbeat at once (a node that has finished need not wait for the period)."""
        self._last_beat = time.monotonic()
        ready = self._ready_seen
        self._heartbeat_pub.publish(KeyValue(key=self.get_name(), value=f'{int(ready)} {self.last_sequence}'))

    def fail(self, message: str, code: int = 1) -> None:
        """Stop the node with ``message`` on stderr and a non-zero exit status."""
        self.get_logger().error(message)
        print(f'{self.get_name()}: error: {message}', file=sys.stderr, flush=True)
        self.exit_code = code
        raise SystemExit(code)

    def close(self) -> None:
        """Release resources before the node is destroyed (the recorder closes its bag)."""


def run_node(factory: Callable[..., BenchNode], argv: list[str] | None = None) -> int:
    """main() of a bench node: init, build, spin, and shut down cleanly on SIGINT or SIGTERM.

    The executor is spun in ``spin_once`` steps so that the signal handlers run (the
    EventsExecutor's ``spin()`` stays in C++ and never sees a signal).
    """
    args = sys.argv if argv is None else argv
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signum)

    # kept until the process exits: a second signal during shutdown must not kill a
    # recorder that is closing its bag
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    node: BenchNode | None = None
    code = 0
    profile_dir = os.environ.get('PIEZO_BENCH_PROFILE')  # developers: cProfile every node
    profiler = None
    if profile_dir:
        import cProfile

        profiler = cProfile.Profile()
        profiler.enable()
    node_name = 'node'
    executor: Any = None
    try:
        node = factory()
        node_name = node.get_name()
        executor = _executor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except NodeStartupError as exc:
        name = os.path.basename(args[0]) if args else 'node'
        print(f'{name}: error: {exc}', file=sys.stderr, flush=True)
        code = 2
    except SystemExit as exc:
        code = int(exc.code) if isinstance(exc.code, int) else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            finally:
                code = code or node.exit_code
                _arm_teardown_watchdog(node_name)
                if executor is not None:
                    executor.shutdown()
                node.destroy_node()
        rclpy.try_shutdown()
        executor = None
        rclpy.get_default_context().destroy()  # the DDS participant and its shared memory go now
        _disarm_teardown_watchdog()
        if profiler is not None and profile_dir:
            profiler.disable()
            profiler.dump_stats(os.path.join(profile_dir, f'{node_name}.prof'))
    if os.environ.get('PIEZO_BENCH_FAST_EXIT') == '1':
        # set by the runner: everything is closed (the recorder's bag included), so skip
        # the interpreter's finalization, which costs ~0.2 s of CPU per node at shutdown
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


#: Longest the DDS teardown may take before the watchdog ends the process (SIGALRM, exit -14);
#: a normal one takes 0.1-0.2 s, all nodes at once on two cores.
TEARDOWN_TIMEOUT_S = 2


def _arm_teardown_watchdog(node_name: str) -> None:
    """Bound the DDS teardown, which runs after everything of value is closed (the bag too).

    Destroying the node while its peers leave too can deadlock inside rclpy / rmw_fastrtps:
    seen here three times in some 400 runs, stuck in ``Node.destroy_node`` (the rcl node's
    finalisation) or in the destruction of a subscription (compare rclpy#1722 and
    rmw_fastrtps#646). Both watchdogs need no Python thread and no GIL: faulthandler's C
    thread writes every thread's stack to the log first, then the kernel's default SIGALRM
    action ends the process, which the runner recognises.
    """
    faulthandler.dump_traceback_later(0.75 * TEARDOWN_TIMEOUT_S, exit=False, file=sys.stderr)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(TEARDOWN_TIMEOUT_S)
    if os.environ.get('PIEZO_BENCH_HANG_TEARDOWN') == node_name:  # fault injection for the tests
        time.sleep(10 * TEARDOWN_TIMEOUT_S)


def _disarm_teardown_watchdog() -> None:
    signal.alarm(0)
    faulthandler.cancel_dump_traceback_later()


def _executor() -> Any:
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()


class FrameJoiner:
    """Collects frames of several topics and hands them over in sequence order, complete.

    ``on_complete(sequence, frames_by_topic)`` is called for 0, 1, 2, ... as soon as every
    topic has delivered that sequence number, whatever the arrival order.
    """

    def __init__(self, topics: tuple[str, ...], on_complete: Callable[[int, dict[str, Frame]], None]) -> None:
        self.topics = topics
        self._pending: dict[str, dict[int, Frame]] = {t: {} for t in topics}
        self._on_complete = on_complete
        self.next_sequence = 0

    def add(self, topic: str, frame: Frame) -> None:
        if frame.sequence < self.next_sequence:
            return  # a transient-local replay of a frame already handled
        self._pending[topic][frame.sequence] = frame
        while all(self.next_sequence in self._pending[t] for t in self.topics):
            seq = self.next_sequence
            frames = {t: self._pending[t].pop(seq) for t in self.topics}
            self.next_sequence += 1
            self._on_complete(seq, frames)

    @property
    def backlog(self) -> int:
        return max((len(p) for p in self._pending.values()), default=0)
