"""The base of the nodes that own sim time: road generator, UTM and player.

A source emits frame ``k`` only while it holds credit: ``k <= min(done of each sink) +
window``, where the sinks (the efficiency monitor, the recorder) report on ``/bench/credit``
the frames they have finished, a quarter window at a time. It starts on the runner's
``/bench/start`` (or by itself with ``autostart``, once its inputs are matched), publishes
``/clock`` at the first sample of a frame, at most every ``clock_period_s`` of wall time
(default 50 ms: every node reads ``/clock`` and each reader costs the publisher; no model
reads the clock, frames carry their own time), and the number of frames on ``/bench/end``
after the last one.
"""

from __future__ import annotations

import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import KeyValue
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, UInt64

from ..frames import MAX_DURATION_S, Frame
from .bench_node import BenchNode
from .parameters import NodeStartupError
from .qos import topic_qos

__all__ = ['FrameSource']


class FrameSource(BenchNode):
    """Publishes frames of ``channels`` on ``topic`` under a credit window."""

    topic = ''

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.frame_size = int(self._declare('frame_size', 100, 'samples per frame', (1, 100000)))
        self.duration_s = float(self._declare('duration_s', 60.0, 'length of the run [s]', (1e-3, MAX_DURATION_S)))
        self.real_time = bool(self._declare('real_time', False, 'pace frames to the wall clock'))
        self.autostart = bool(self._declare('autostart', False, 'start without the runner once inputs match'))
        self.clock_period_s = float(
            self._declare('clock_period_s', 0.05, 'least wall time between /clock messages [s]', (0.0, 10.0))
        )
        self._last_clock_wall = -1e9
        sinks = self._declare('sinks', ['efficiency_monitor'], 'nodes whose credit gates the source')
        self.sinks = [str(s) for s in sinks if str(s)]
        self.sample_period_s = 1.0 / self.sample_rate_hz
        self.total_samples = round(self.duration_s * self.sample_rate_hz) + 1
        if self.total_samples < 3:
            msg = f'duration_s {self.duration_s} gives fewer than 3 samples'
            raise NodeStartupError(msg)
        self.total_frames = math.ceil(self.total_samples / self.frame_size)
        self._credit = dict.fromkeys(self.sinks, -1)
        self._next = 0
        self._started = False
        self._end_sent = False
        self._start_wall = 0.0
        self._clock_pub = self.create_publisher(Clock, '/clock', topic_qos('/clock'))
        self._end_pub = self.create_publisher(UInt64, '/bench/end', topic_qos('/bench/end'))
        self.create_subscription(Bool, '/bench/start', self._on_start, topic_qos('/bench/start'))
        self.create_subscription(KeyValue, '/bench/credit', self._on_credit, topic_qos('/bench/credit'))
        self._pace_timer: Any = None
        if self.autostart:
            self._auto_timer = self.create_timer(0.05, self._try_autostart, clock=self._wall_clock)

    # subclass interface ---------------------------------------------------------------
    def produce(self, sequence: int, first_sample: int, n_samples: int) -> Frame:
        raise NotImplementedError

    # --------------------------------------------------------------------------------------
    def _try_autostart(self) -> None:
        if not self._started and self.ready:
            self._auto_timer.cancel()
            self._begin()

    def _on_start(self, msg: Bool) -> None:
        if msg.data and not self._started:
            self._begin()

    def _begin(self) -> None:
        self._started = True
        self._start_wall = time.monotonic()
        if self.real_time:
            period = self.frame_size * self.sample_period_s
            self._pace_timer = self.create_timer(min(period / 4.0, 0.05), self._pump, clock=self._wall_clock)
        self._pump()

    def _on_credit(self, msg: KeyValue) -> None:
        if msg.key in self._credit:
            try:
                self._credit[msg.key] = max(self._credit[msg.key], int(msg.value))
            except ValueError:
                self.get_logger().warning(f'ignoring malformed credit {msg.value!r} from {msg.key}')
            self._pump()

    def _allowed(self) -> int:
        """Highest sequence number the credit window allows now."""
        if not self._credit:
            return self.total_frames - 1
        return min(self._credit.values()) + self.window

    def _pump(self) -> None:
        if not self._started:
            return
        while self._next < self.total_frames and self._next <= self._allowed():
            if self.real_time:
                due = self._start_wall + self._next * self.frame_size * self.sample_period_s
                if time.monotonic() < due:
                    return
            first = self._next * self.frame_size
            n = min(self.frame_size, self.total_samples - first)
            frame = self.produce(self._next, first, n)
            now = time.monotonic()
            if now - self._last_clock_wall >= self.clock_period_s or self._next == self.total_frames - 1:
                self._last_clock_wall = now
                self._publish_clock(frame.t0_s)
            self.publish_frame(self.output, frame)
            self.last_sequence = self._next
            self._next += 1
        if self._next >= self.total_frames and not self._end_sent:
            self._end_sent = True
            self._end_pub.publish(UInt64(data=self.total_frames))
            if self._pace_timer is not None:
                self._pace_timer.cancel()

    def _publish_clock(self, t_s: float) -> None:
        sec = math.floor(t_s)
        self._clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=round((t_s - sec) * 1e9) % 1_000_000_000)))
