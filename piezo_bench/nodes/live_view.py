"""live_view: the bench in Foxglove while it runs, served with the foxglove SDK's WebSocket server.

`LiveView` is the viewer's side: fed serialized frames, the running efficiency and the final
report, it turns each frame into per-sample JSON messages (`piezo_bench.foxglove_view`),
decimated to ``display_rate_hz`` of sim time, logged at their sim time, and the server's time
follows sim time. Two hosts feed it:

- the ``live_view`` node (this module's executable): it reads the frame topics the way the
  recorder does (taken every poll period, several frames a wake-up), but it is no sink: it
  sends no credits and reads best-effort, so it can never hold the lockstep back;
- the recorder (``live:=true``): it hands the view the frames it takes for the bag anyway, so
  a recorded run with a live view costs the publishers no extra reader (``piezo-bench run
  ... --bag DIR --live`` does this).

Either way a viewer that cannot keep up loses display samples, never bench frames. What the
view is handed it shows and sends in bursts, every `SEND_PERIOD_S` of wall time (its host
calls `send_if_due` on a timer too, so that a run that stalls still shows its last frames). Each send
wakes the SDK's network thread and the viewer: on a machine the bench keeps busy, one wake-up
for a burst cost a tenth of one for each message (measured: 280 messages, 0.0015 s of CPU in
the server's process against 0.02 s). And a host that hands over frames between its own
work, as the recorder does, evicts the view's caches every time: the frames of a burst,
handled together, took half the CPU they took one at a time. Open
``ws://HOST:PORT`` in Foxglove (or Lichtblick) with ``config/foxglove_layout.json``.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String

from ..foxglove_view import (
    DEFAULT_DISPLAY_RATE_HZ,
    DEFAULT_TOPICS,
    EFFICIENCY_CHANNEL,
    HYSTERESIS_CHANNEL,
    REPORT_CHANNEL,
    HysteresisLoop,
    decimation,
    display_count,
    efficiency_sample,
    foxglove_channel,
    samples,
    schemas,
)
from ..frames import Frame, FrameHeader, decode_cdr, frame_info
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import NodeStartupError, declare_parameter
from .qos import qos_profile, topic_qos

__all__ = ['LINGER_S', 'MAX_RATE_HZ', 'SEND_PERIOD_S', 'LiveView', 'LiveViewNode', 'declare_live_view', 'main']

#: Wall time between two bursts of messages and time broadcasts [s]: a plot that moves ten
#: times a second moves smoothly, and each burst wakes the server's thread and the viewer once.
SEND_PERIOD_S = 0.1
#: How long a stopping view leaves its server running while a viewer is connected [s]: the SDK
#: has no flush, and its stop drops what its network thread has not yet written.
LINGER_S = 0.2
#: Most messages a channel sends per second of wall time, by default: the display rate of a
#: real-time run and a fifth more, so that a real-time run is never thinned (a burst that
#: comes late holds more frames than the budget of one period, and budgets are whole
#: messages); a faster run shows evenly fewer points.
MAX_RATE_HZ = 1.2 * DEFAULT_DISPLAY_RATE_HZ


def declare_live_view(node: BenchNode, prefix: str = '') -> LiveView:
    """Declare the live view's parameters on ``node`` (``prefix``: e.g. ``live.`` in the
    recorder) and start its server; a bad parameter or a port in use is a `NodeStartupError`."""

    def declare(name: str, default: Any, description: str, bounds: tuple[float, float] | None = None) -> Any:
        return declare_parameter(node, prefix + name, default, description, bounds)

    host = str(declare('host', '127.0.0.1', 'address the WebSocket server listens on'))
    port = int(declare('port', 8765, 'its TCP port', (1, 65535)))
    display_rate_hz = float(
        declare('display_rate_hz', DEFAULT_DISPLAY_RATE_HZ, 'samples shown per second of sim time', (0.1, 1e6))
    )
    max_rate_hz = float(
        declare('max_rate_hz', MAX_RATE_HZ, 'most messages a channel sends per second of wall time', (1.0, 1e6))
    )
    topics = [str(t) for t in declare('topics', list(DEFAULT_TOPICS), 'frame topics to show') or []]
    if not topics:  # an empty list parameter comes back as no value at all
        raise NodeStartupError(f'parameter {prefix}topics: name at least one frame topic to show')
    try:
        view = LiveView(host, port, topics, display_rate_hz, max_rate_hz, node.get_logger())
    except ValueError as exc:
        raise NodeStartupError(f'parameter {prefix}topics: {exc}') from None
    except OSError as exc:
        raise NodeStartupError(str(exc)) from None
    node.get_logger().info(f'live view on ws://{host}:{port} ({", ".join(view.channels)})')
    return view


class LiveView:
    """A Foxglove WebSocket server of the bench's frames, one JSON channel per frame topic,
    plus the hysteresis loop, the running efficiency and the final report."""

    def __init__(
        self, host: str, port: int, topics: list[str], display_rate_hz: float, max_rate_hz: float, logger: Any
    ) -> None:
        self.topics = tuple(topics)
        view = schemas(self.topics)  # ValueError: not a frame topic of the contract
        import foxglove

        try:
            self.server = foxglove.start_server(
                name='piezo_bench', host=host, port=port, capabilities=[foxglove.Capability.Time]
            )
        except Exception as exc:  # the SDK raises its own error for a port in use or a bad host
            why = 'the port is in use' if 'Address already in use' in str(exc) else str(exc)
            raise OSError(f'cannot serve the live view on {host}:{port}: {why}') from None
        self.display_rate_hz = display_rate_hz
        self.logger = logger
        self._budgets = {name: _Budget(max_rate_hz) for name in view}
        self.channels = {name: foxglove_channel(name) for name in view}
        self._loop = HysteresisLoop() if HYSTERESIS_CHANNEL in view else None
        # the loop's frames by sequence number until their twin comes: header and serialized frame
        self._pending: dict[str, dict[int, tuple[FrameHeader, bytes]]] = {'/stack/voltage': {}, '/load/current': {}}
        self._latest: dict[str, int] = {}
        self._loop_next = 0
        self._sim_time_ns = 0
        self._time_sent_ns = -1
        self._inbox: list[tuple[Callable[[str, bytes, list[_Shown]], None], str, bytes]] = []  # (handler, topic, raw)
        self._outbox: list[tuple[Any, bytes, int]] = []  # (channel, JSON, log time)
        self._sent_at = time.monotonic()  # wall clock of the last burst

    @property
    def waiting(self) -> int:
        """Frames and running figures handed over and not yet shown."""
        return len(self._inbox)

    def frame(self, topic: str, raw: bytes) -> None:
        """One serialized frame of ``topic`` (one of `topics`), shown at the next burst (this
        call's, if one is due)."""
        self._inbox.append((self._collect_frame, topic, raw))
        self.send_if_due()

    def efficiency(self, raw: bytes) -> None:
        """A serialized ``/efficiency`` message: the running figures, shown at the next burst."""
        self._inbox.append((self._collect_efficiency, EFFICIENCY_CHANNEL, raw))

    def send_if_due(self) -> None:
        """A burst, if something waits and the last one is `SEND_PERIOD_S` old."""
        if self._inbox and time.monotonic() - self._sent_at >= SEND_PERIOD_S:
            self.send()

    def _collect_frame(self, topic: str, raw: bytes, to_show: list[_Shown]) -> None:
        """Into ``to_show``: the frame, by its header, for a channel someone watches (its samples
        are decoded only if some go out: most frames of a fast run show nothing); and the
        loop's frame once its twin is in (the current is integrated for every frame)."""
        header = frame_info(raw)
        self._sim_time_ns = max(self._sim_time_ns, round(header.end_s * 1e9))
        if self.channels[topic].base.has_sinks():
            to_show.append((topic, header, lambda: decode_cdr(raw)))
        if self._loop is not None and topic in self._pending:
            self._join_loop(topic, header, raw, to_show)

    def _collect_efficiency(self, _: str, raw: bytes, to_show: list[_Shown]) -> None:
        """The running figures go out as they are: a few a second, never thinned."""
        channel = self.channels[EFFICIENCY_CHANNEL].base
        if not channel.has_sinks():
            return
        for status in deserialize_message(raw, DiagnosticArray).status:
            sample = efficiency_sample({kv.key: kv.value for kv in status.values})
            if sample is not None:
                self._outbox.append((channel, sample[1], sample[0]))

    def _join_loop(self, topic: str, header: FrameHeader, raw: bytes, to_show: list[_Shown]) -> None:
        """Pair the voltage and the current frame of one sequence number into the loop's frame.
        Each topic's frames come in order, so pairs complete in order too."""
        assert self._loop is not None
        is_voltage = topic == '/stack/voltage'
        mine = self._pending[topic]
        other = self._pending['/load/current' if is_voltage else '/stack/voltage']
        self._latest[topic] = header.sequence
        twin = other.pop(header.sequence, None)
        if twin is None:
            mine[header.sequence] = (header, raw)
        else:
            sequence = header.sequence
            if sequence != self._loop_next:
                self.logger.warning(
                    f'frames {self._loop_next}-{sequence - 1} of /stack/voltage or /load/current did not reach the '
                    "live view (best effort): the hysteresis loop's charge axis is offset from here on"
                )
            self._loop_next = sequence + 1
            voltage_header, voltage_raw = (header, raw) if is_voltage else twin
            current_raw = twin[1] if is_voltage else raw
            charge = self._loop.charge(decode_cdr(current_raw))  # every frame: the integral
            if self.channels[HYSTERESIS_CHANNEL].base.has_sinks():
                to_show.append(
                    (HYSTERESIS_CHANNEL, voltage_header, functools.partial(_loop_frame, voltage_raw, charge))
                )
        if (mine or other) and len(self._latest) == 2:  # a frame whose twin was lost (best effort) is not waited for
            passed = min(self._latest.values())
            for pending in (mine, other):
                for stale in [k for k in pending if k < passed]:
                    del pending[stale]

    def _queue_samples(self, to_show: list[_Shown], now: float) -> None:
        """The display samples of a burst's frames into the outbox: per channel every
        ``step``-th sample of the run, ``step`` the display rate's or, where that would exceed
        the channel's budget, the least multiple of it that does not (so that a fast run shows
        its samples evenly spaced within the burst, however few); a budget that still runs out
        cuts the tail."""
        by_channel: dict[str, list[tuple[FrameHeader, Callable[[], Frame]]]] = {}
        for name, header, build in to_show:
            by_channel.setdefault(name, []).append((header, build))
        for name, frames in by_channel.items():
            budget = self._budgets[name]
            allowed = budget.refill(now)
            base = decimation(frames[0][0].period_s, self.display_rate_hz)
            step, wanted = base, _count(frames, base)
            if wanted > allowed > 0:
                factor = math.ceil(wanted / allowed)
                while _count(frames, base * factor) > allowed:
                    factor += 1
                step = base * factor
            channel = self.channels[name].base  # the SDK's own log(): JSON bytes, no re-encoding
            left = allowed
            for header, build in frames:
                if left <= 0:
                    break
                n = min(left, display_count(header.t0_s, header.period_s, header.n_samples, step))
                if n > 0:  # what the budget drops is not decoded
                    self._outbox.extend((channel, message, t) for t, message in samples(build(), step, limit=n))
                    left -= n
            budget.spend(allowed - left)

    def send(self) -> None:
        """Show what waits, send it and sim time to the viewer's clock: one burst (see the module
        docstring; handling the frames together costs half what one at a time does)."""
        now = time.monotonic()
        inbox, self._inbox = self._inbox, []
        to_show: list[_Shown] = []
        for collect, topic, raw in inbox:
            collect(topic, raw, to_show)
        self._queue_samples(to_show, now)
        self._sent_at = now
        outbox, self._outbox = self._outbox, []
        for channel, message, log_time in outbox:
            channel.log(message, log_time, None)
        if self._sim_time_ns > self._time_sent_ns:
            self._time_sent_ns = self._sim_time_ns
            self.server.broadcast_time(self._sim_time_ns)

    def report(self, text: str) -> None:
        """The final report (JSON): sent at once, after what waits, and never dropped."""
        self.send()  # ... and the clock at the run's end
        self.channels[REPORT_CHANNEL].log(text.encode(), log_time=self._sim_time_ns)

    def stop(self, linger: bool = True) -> None:
        """Send what waits and stop; a connected viewer gets `LINGER_S` to receive it first
        (``linger``). The server stops even if the last burst fails."""
        try:
            self.send()
            if linger and any(channel.base.has_sinks() for channel in self.channels.values()):
                time.sleep(LINGER_S)
        finally:
            self.server.stop()


class LiveViewNode(BenchNode):
    """The live view as a node of its own: best-effort, polled readers of the frame topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('live_view', **kwargs)
        self.view = declare_live_view(self)
        viewer = qos_profile('viewer')
        for topic in self.view.topics:  # ready once every one has a publisher: the view misses no start
            self._inputs.append(
                self.subscribe_serialized(
                    Float64MultiArray, topic, lambda raw, topic=topic: self.view.frame(topic, raw), viewer, polled=True
                )
            )
        self.subscribe_serialized(
            DiagnosticArray, '/efficiency', self.view.efficiency, topic_qos('/efficiency'), polled=True
        )
        self.create_subscription(
            String, REPORT_CHANNEL, lambda msg: self.view.report(msg.data), topic_qos(REPORT_CHANNEL)
        )
        self.create_timer(SEND_PERIOD_S, self.view.send_if_due, clock=self._wall_clock)

    def close(self) -> None:
        self.take_everything()  # what arrived before the stop is shown too, the final report included
        self.view.stop()


def _loop_frame(voltage_raw: bytes, charge: Any) -> Frame:
    return HysteresisLoop.frame(decode_cdr(voltage_raw), charge)


#: A frame of a burst to show on a channel: (channel, its header, what decodes it).
_Shown = tuple[str, FrameHeader, Callable[[], Frame]]


def _count(frames: list[tuple[FrameHeader, Callable[[], Frame]]], step: int) -> int:
    return sum(display_count(h.t0_s, h.period_s, h.n_samples, step) for h, _ in frames)


class _Budget:
    """How many messages a channel may send at a burst: ``rate_hz`` a second of wall time on
    average, a token bucket that holds four bursts' worth (a burst that holds more frames
    than most, its channel's frames late for the one before, sends what that one saved) and
    starts with one."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.capacity = max(1.0, 4.0 * rate_hz * SEND_PERIOD_S)
        self.tokens = max(1.0, rate_hz * SEND_PERIOD_S)
        self._last = time.monotonic()

    def refill(self, now: float) -> int:
        """The messages allowed at ``now``."""
        self.tokens = min(self.capacity, self.tokens + (now - self._last) * self.rate_hz)
        self._last = now
        return int(self.tokens)

    def spend(self, n: int) -> None:
        self.tokens -= n


def main(args: list[str] | None = None) -> int:
    return run_node(LiveViewNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
