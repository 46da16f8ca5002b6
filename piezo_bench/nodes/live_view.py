"""live_view: the bench in Foxglove while it runs, served with the foxglove SDK's WebSocket server.

It reads frame topics the way the recorder does (taken every poll period, several frames a
wake-up) but it is no sink: it sends no credits, and it reads best-effort, so it can never
hold the lockstep back; a viewer that cannot keep up loses display samples, never bench
frames. Each frame becomes per-sample JSON messages (`piezo_bench.foxglove_view`),
decimated to ``display_rate_hz`` of sim time, logged at their sim time; the running
efficiency and the final report go out too, and the server's time follows sim time.
Open ``ws://HOST:PORT`` in Foxglove (or Lichtblick) with ``config/foxglove_layout.json``.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from ..foxglove_view import (
    DEFAULT_DISPLAY_RATE_HZ,
    DEFAULT_TOPICS,
    EFFICIENCY_CHANNEL,
    HYSTERESIS_CHANNEL,
    REPORT_CHANNEL,
    HysteresisLoop,
    decimation,
    efficiency_sample,
    samples,
    schema_json,
    schemas,
)
from ..frames import Frame, decode_cdr
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import NodeStartupError
from .qos import topic_qos

__all__ = ['LiveViewNode', 'main']

#: best-effort, volatile: the writers never wait for this reader nor keep history for it
_VIEWER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=64,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


class LiveViewNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('live_view', **kwargs)
        host = str(self._declare('host', '127.0.0.1', 'address the WebSocket server listens on'))
        port = int(self._declare('port', 8765, 'its TCP port', (1, 65535)))
        self.display_rate_hz = float(
            self._declare(
                'display_rate_hz', DEFAULT_DISPLAY_RATE_HZ, 'samples shown per second of sim time', (0.1, 1e6)
            )
        )
        self.max_rate_hz = float(
            self._declare('max_rate_hz', 500.0, 'most messages a channel sends per second of wall time', (1.0, 1e6))
        )
        topics = [str(t) for t in self._declare('topics', list(DEFAULT_TOPICS), 'frame topics to show')]
        try:
            self.view = schemas(topics)
        except ValueError as exc:
            raise NodeStartupError(f'parameter topics: {exc}') from None
        import foxglove

        try:
            self.server = foxglove.start_server(
                name='piezo_bench', host=host, port=port, capabilities=[foxglove.Capability.Time]
            )
        except Exception as exc:  # the SDK raises its own error for a port in use or a bad host
            raise NodeStartupError(f'cannot serve the live view on {host}:{port}: {exc}') from None
        self._budget = {name: _Budget(self.max_rate_hz) for name in self.view}
        self.channels = {
            name: foxglove.Channel(
                name, schema=foxglove.Schema(name=name.strip('/').replace('/', '.'), encoding='jsonschema',
                                             data=schema_json(name)), message_encoding='json')
            for name in self.view
        }  # fmt: skip
        self.get_logger().info(f'live view on ws://{host}:{port} ({", ".join(self.view)})')
        self._loop = HysteresisLoop() if HYSTERESIS_CHANNEL in self.view else None
        self._pending: dict[str, dict[int, Frame]] = {'/stack/voltage': {}, '/load/current': {}}
        self._latest: dict[str, int] = {}
        self._sim_time_ns = 0
        for topic in topics:
            self.subscribe_serialized(Float64MultiArray, topic, self._on_frame(topic), _VIEWER_QOS, polled=True)
        self.create_subscription(DiagnosticArray, '/efficiency', self._on_efficiency, topic_qos('/efficiency'))
        self.create_subscription(String, REPORT_CHANNEL, self._on_report, topic_qos(REPORT_CHANNEL))

    def _on_frame(self, topic: str) -> Any:
        def on_message(raw: bytes) -> None:
            frame = decode_cdr(raw)
            step = decimation(frame.period_s, self.display_rate_hz)
            self._log(topic, samples(frame, step))
            self._advance_time(frame)
            if self._loop is not None and topic in self._pending:
                self._join_loop(topic, frame, step)

        return on_message

    def _join_loop(self, topic: str, frame: Frame, step: int) -> None:
        assert self._loop is not None
        self._pending[topic][frame.sequence] = frame
        voltage, current = self._pending['/stack/voltage'], self._pending['/load/current']
        for sequence in sorted(set(voltage) & set(current)):
            self._log(HYSTERESIS_CHANNEL, self._loop.add(voltage.pop(sequence), current.pop(sequence), step))
        self._latest[topic] = frame.sequence
        if len(self._latest) == 2:  # a frame whose twin was lost on the way (best effort) is not waited for
            passed = min(self._latest.values())
            for pending in (voltage, current):
                for stale in [k for k in pending if k < passed]:
                    del pending[stale]

    def _log(self, name: str, messages: list[tuple[int, bytes]]) -> None:
        """Send what the channel's wall-clock budget allows to whoever subscribed; drop the rest."""
        channel = self.channels[name].base  # the SDK's own log(): JSON bytes, no re-encoding
        if not channel.has_sinks():
            return
        for log_time, message in messages[: self._budget[name].take(len(messages))]:
            channel.log(message, log_time, None)

    def _advance_time(self, frame: Frame) -> None:
        end = round((frame.t0_s + (frame.n_samples - 1) * frame.period_s) * 1e9)
        if end > self._sim_time_ns:
            self._sim_time_ns = end
            self.server.broadcast_time(end)

    def _on_efficiency(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            sample = efficiency_sample({kv.key: kv.value for kv in status.values})
            if sample is not None:
                self._log(EFFICIENCY_CHANNEL, [sample])

    def _on_report(self, msg: String) -> None:
        self.channels[REPORT_CHANNEL].log(msg.data.encode(), log_time=self._sim_time_ns)  # once: never dropped

    def close(self) -> None:
        self.take_polled()  # what arrived before the stop is shown too
        self.server.stop()


class _Budget:
    """A token bucket: at most ``rate_hz`` messages a second of wall time, a fifth of a second's worth at once."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.tokens = rate_hz / 5.0
        self.last = time.monotonic()

    def take(self, wanted: int) -> int:
        now = time.monotonic()
        self.tokens = min(self.rate_hz / 5.0, self.tokens + (now - self.last) * self.rate_hz)
        self.last = now
        granted = min(wanted, int(self.tokens))
        self.tokens -= granted
        return granted


def main(args: list[str] | None = None) -> int:
    return run_node(LiveViewNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
