"""`BenchNode`: what every bench node shares — frame I/O, readiness, heartbeat, credits.

Frame topics are reliable and transient-local with a history of at least twice the credit
window (`piezo_bench.contract`), so no frame is ever dropped and a reader that matches late
still gets every frame the source was allowed to send.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..contract import TOPICS
from ..frames import CREDIT_WINDOW_FRAMES, Frame, decode_cdr, encode_cdr, encode_into
from .parameters import declare_parameter
from .polling import PolledSubscriptions
from .qos import frame_qos, topic_qos

__all__ = ['BenchNode']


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
        self.sample_rate_hz = float(
            self._declare('sample_rate_hz', 1000.0, 'sample rate of the bench [Hz]', (1.0, 1e6))
        )
        self.fast_exit = bool(
            self._declare('fast_exit', False, 'skip the interpreter finalization after a clean shutdown (the runner)')
        )
        self.profile_dir = str(self._declare('profile_dir', '', "write a cProfile of the node's run to DIR/NAME.prof"))
        self.run_token = str(
            self._declare('run', '', "the bench run's token (the runner's): a latched law of another run is refused")
        )
        self._polled = PolledSubscriptions(self)  # inputs no executor sees: see subscribe_serialized
        self.exit_code = 0
        self.last_sequence = -1
        self._inputs: list[Any] = []
        self._heartbeat_pub = self.create_publisher(KeyValue, '/bench/heartbeat', topic_qos('/bench/heartbeat'))
        self._credit_pub: Any = None  # sinks only: see enable_credits
        self._credit_every = max(1, self.window // 4)
        self._credit_sent = -1
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_seen = False
        self._last_beat = -1e9
        self._heartbeat_timer = self.create_timer(min(0.02, self.heartbeat_s), self._beat, clock=self._wall_clock)

    def _declare(self, name: str, default: Any, description: str, bounds: tuple[float, float] | None = None) -> Any:
        return declare_parameter(self, name, default, description, bounds)

    # frames -------------------------------------------------------------------------------
    def frame_publisher(self, topic: str) -> Any:
        _require_frame_topic(topic)
        return self.create_publisher(Float64MultiArray, topic, frame_qos(self.window))

    def latch_law(self, topic: str, **values: float) -> Any:
        """Announce a port law (``/stack/law``, ``/strut/law``) on its latched topic: a frame of one
        sample per channel, kept for every reader that matches later. Returns the publisher."""
        publisher = self.create_publisher(Float64MultiArray, topic, topic_qos(topic))
        law = Frame.of(0, 0.0, 0.0, **{name: [value] for name, value in values.items()})
        publisher.publish(encode_into(Float64MultiArray(), law, MultiArrayDimension))
        return publisher

    # credits (sinks only) ----------------------------------------------------------------
    def enable_credits(self) -> None:
        """Make this node a sink: it will report finished frames on ``/bench/credit``."""
        self._credit_pub = self.create_publisher(KeyValue, '/bench/credit', topic_qos('/bench/credit'))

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
        _require_frame_topic(topic)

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
        if not self._polled:  # the first one: one timer takes them all
            self.create_timer(self.poll_period_s, self.take_polled, clock=self._wall_clock)
        return self._polled.add(msg_type, topic, callback, qos)

    def _taking_polled_first(self, callback: Callable[[bytes], None]) -> Callable[[bytes], None]:
        def on_message(raw: bytes) -> None:
            if self._polled:
                self.take_polled()  # e.g. the quarter car's road frames, before its motion frame
            callback(raw)

        return on_message

    def take_polled(self) -> None:
        """Take every message waiting on the polled subscriptions and handle it."""
        self._polled.take_all()

    def take_everything(self) -> None:
        """Take every message waiting for this node, polled or not (a recorder that stops)."""
        self.take_polled()
        self._polled.drain(list(self.subscriptions))

    def destroy_node(self) -> None:
        self._polled.destroy()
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

    def refuse_other_run(self, topic: str, run: str | None) -> None:
        """Stop the node if ``topic`` came from a node of another bench run (``run``, its token)."""
        if run is None or not self.run_token or run == self.run_token:
            return
        domain = os.environ.get('ROS_DOMAIN_ID', '0')
        self.fail(
            f'{topic} came from another bench run (run {run}; this is run {self.run_token}): another bench, '
            f'or a node left from one, is on ROS_DOMAIN_ID={domain}; stop it or run on another domain'
        )

    def fail(self, message: str, code: int = 1) -> None:
        """Stop the node with ``message`` on stderr and a non-zero exit status."""
        self.get_logger().error(message)
        print(f'{self.get_name()}: error: {message}', file=sys.stderr, flush=True)
        self.exit_code = code
        raise SystemExit(code)

    def close(self) -> None:
        """Release resources before the node is destroyed (the recorder closes its bag)."""


def _require_frame_topic(topic: str) -> None:
    spec = TOPICS.get(topic)
    if spec is not None and not spec.is_frame:
        msg = f'{topic} is a {spec.qos} topic of the contract, not a frame topic'
        raise ValueError(msg)
