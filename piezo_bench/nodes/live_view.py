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

import math
import time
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
    efficiency_sample,
    foxglove_channel,
    sample_count,
    samples,
    schemas,
)
from ..frames import Frame, decode_cdr
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import NodeStartupError
from .qos import qos_profile, topic_qos

__all__ = ['LiveViewNode', 'main']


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
        self._thinning = {name: _Thinning(self.max_rate_hz) for name in self.view}
        self.channels = {name: foxglove_channel(name) for name in self.view}
        self.get_logger().info(f'live view on ws://{host}:{port} ({", ".join(self.view)})')
        self._loop = HysteresisLoop() if HYSTERESIS_CHANNEL in self.view else None
        self._pending: dict[str, dict[int, Frame]] = {'/stack/voltage': {}, '/load/current': {}}
        self._latest: dict[str, int] = {}
        self._loop_next = 0
        self._sim_time_ns = 0
        viewer = qos_profile('viewer')
        for topic in topics:  # ready once every one has a publisher: the view misses no start
            self._inputs.append(
                self.subscribe_serialized(Float64MultiArray, topic, self._on_frame(topic), viewer, polled=True)
            )
        self.subscribe_serialized(
            DiagnosticArray, '/efficiency', self._on_efficiency, topic_qos('/efficiency'), polled=True
        )
        self.create_subscription(String, REPORT_CHANNEL, self._on_report, topic_qos(REPORT_CHANNEL))

    def _on_frame(self, topic: str) -> Any:
        def on_message(raw: bytes) -> None:
            frame = decode_cdr(raw)
            self._log(topic, frame)
            self._advance_time(frame)
            if self._loop is not None and topic in self._pending:
                self._join_loop(topic, frame)

        return on_message

    def _join_loop(self, topic: str, frame: Frame) -> None:
        assert self._loop is not None
        self._pending[topic][frame.sequence] = frame
        voltage, current = self._pending['/stack/voltage'], self._pending['/load/current']
        for sequence in sorted(set(voltage) & set(current)):
            if sequence != self._loop_next:
                self.get_logger().warning(
                    f'frames {self._loop_next}-{sequence - 1} of /stack/voltage or /load/current did not reach the '
                    "live view (best effort): the hysteresis loop's charge axis is offset from here on"
                )
            self._loop_next = sequence + 1
            self._log(HYSTERESIS_CHANNEL, self._loop.add(voltage.pop(sequence), current.pop(sequence)))
        self._latest[topic] = frame.sequence
        if len(self._latest) == 2:  # a frame whose twin was lost on the way (best effort) is not waited for
            passed = min(self._latest.values())
            for pending in (voltage, current):
                for stale in [k for k in pending if k < passed]:
                    del pending[stale]

    def _log(self, name: str, frame: Frame) -> None:
        """Send a frame's display samples to whoever subscribed the channel, thinned to its budget."""
        channel = self.channels[name].base  # the SDK's own log(): JSON bytes, no re-encoding
        if not channel.has_sinks():
            return  # nobody watches: nothing is built
        thinning = self._thinning[name]
        step = thinning.step(decimation(frame.period_s, self.display_rate_hz), frame.n_samples)
        granted = thinning.take(sample_count(frame, step))  # what the budget drops is not built
        for log_time, message in samples(frame, step, limit=granted):
            channel.log(message, log_time, None)

    def _advance_time(self, frame: Frame) -> None:
        end = round((frame.t0_s + (frame.n_samples - 1) * frame.period_s) * 1e9)
        if end > self._sim_time_ns:
            self._sim_time_ns = end
            self.server.broadcast_time(end)

    def _on_efficiency(self, raw: bytes) -> None:
        channel = self.channels[EFFICIENCY_CHANNEL].base
        if not channel.has_sinks():
            return
        for status in deserialize_message(raw, DiagnosticArray).status:
            sample = efficiency_sample({kv.key: kv.value for kv in status.values})
            if sample is not None:
                channel.log(sample[1], sample[0], None)

    def _on_report(self, msg: String) -> None:
        self.channels[REPORT_CHANNEL].log(msg.data.encode(), log_time=self._sim_time_ns)  # once: never dropped

    def close(self) -> None:
        self.take_everything()  # what arrived before the stop is shown too, the final report included
        self.server.stop()


class _Thinning:
    """How sparsely a channel's samples go out. At least every ``step``-th sample of sim time;
    when the run goes so fast that more than ``rate_hz`` a second of wall time would go out,
    evenly more sparsely (measured over a quarter second); a token bucket of a fifth of a
    second's worth catches what is left of the bursts (frames come several to a poll)."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.factor = 1
        self._since = time.monotonic()
        self._samples = 0
        self._tokens = rate_hz / 5.0
        self._last = self._since

    def step(self, base_step: int, n_samples: int) -> int:
        now = time.monotonic()
        self._samples += n_samples
        if now - self._since >= 0.25:
            wanted = self._samples / base_step / (now - self._since)  # messages a second at base_step
            self.factor = max(1, math.ceil(wanted / self.rate_hz))
            self._since, self._samples = now, 0
        return base_step * self.factor

    def take(self, wanted: int) -> int:
        now = time.monotonic()
        self._tokens = min(self.rate_hz / 5.0, self._tokens + (now - self._last) * self.rate_hz)
        self._last = now
        granted = min(wanted, int(self._tokens))
        self._tokens -= granted
        return granted


def main(args: list[str] | None = None) -> int:
    return run_node(LiveViewNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
