"""recorder: every bench topic into a rosbag2 bag (MCAP by default), crash-safe.

Messages are taken serialized (no Python message objects) and written with the sim time
of their frame, with the QoS their publishers offer. The run's configuration (the latched
``/bench/config``) goes into the bag both as that topic and as the bag's ``custom_data``.
The bag is split every ``split_frames`` frames: what was written before a SIGKILL stays
readable; SIGINT, SIGTERM or an error in this node close the bag cleanly.

With ``live:=true`` the recorder also serves the live view (`live_view.LiveView`, its
parameters under ``live.``) from the frames it takes for the bag: no more readers for the
publishers to serve. The view never costs the bag anything: if it fails, it stops with a
warning and the recording goes on.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from std_msgs.msg import String, UInt64

from .. import __version__
from ..bag import BagError, SplitBagWriter
from ..contract import DEFAULT_RECORDED, FRAME_TOPICS, TOPICS, QosSpec, qos_spec
from ..frames import FrameError, frame_header
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import NodeStartupError
from .qos import message_class, qos_profile

if TYPE_CHECKING:
    from .live_view import LiveView

__all__ = ['RecorderNode', 'main']

_INFINITE = QosTime(sec=2147483647, nsec=4294967295)


def _bag_qos(spec: QosSpec) -> list[Qos]:
    """The offered QoS the bag's metadata says for a topic: the contract's, in rosbags' terms."""
    return [
        Qos(
            history=QosHistory.KEEP_LAST,
            depth=spec.depth,
            reliability=QosReliability.RELIABLE if spec.reliable else QosReliability.BEST_EFFORT,
            durability=QosDurability.TRANSIENT_LOCAL if spec.transient_local else QosDurability.VOLATILE,
            deadline=_INFINITE,
            lifespan=_INFINITE,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=_INFINITE,
            avoid_ros_namespace_conventions=False,
        )
    ]


class RecorderNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        bag_path = str(self._declare('bag_path', '', 'folder of the bag to write (must not exist)'))
        storage = str(self._declare('storage', 'mcap', 'mcap or sqlite3'))
        self.split_frames = int(
            self._declare('split_frames', 100, 'frames per split file (bounds a crash loss)', (1, 10**6))
        )
        topics = [str(t) for t in self._declare('topics', list(DEFAULT_RECORDED), 'topics to record')]
        everywhere = [t for t in FRAME_TOPICS if not TOPICS[t].circuit_only]  # a circuit's: the runner adds them
        credit = [str(t) for t in self._declare('credit_topics', everywhere, 'frame topics a frame needs')]
        live = bool(self._declare('live', False, 'serve the live view too (its parameters under live.)'))
        wait_for_config = bool(
            self._declare('wait_for_config', False, 'credit no frame before /bench/config is in the bag')
        )
        if not bag_path:
            raise NodeStartupError('parameter bag_path is required')
        unknown = [t for t in topics if t not in TOPICS]
        if unknown:
            raise NodeStartupError(f'parameter topics: not bench topics: {", ".join(unknown)}')
        self.view: LiveView | None = None
        if live:  # before the bag: a port in use leaves no empty bag behind
            from .live_view import SEND_PERIOD_S, declare_live_view

            self.view = declare_live_view(self, 'live.')
            # a burst even when no frame comes: a run that stalls shows its last frames
            self.create_timer(
                SEND_PERIOD_S, lambda: self._in_view(lambda view: view.send_if_due()), clock=self._wall_clock
            )
        try:
            self.bag = SplitBagWriter(bag_path, storage)
        except BagError as exc:
            if self.view is not None:
                self.view.stop()
            raise NodeStartupError(str(exc)) from exc
        self.bag.set_custom_data('piezo_bench.version', __version__)
        self.credit_topics = tuple(t for t in credit if t in topics)
        self._done: dict[str, int] = dict.fromkeys(self.credit_topics, -1)
        self._credited = -1
        self._sim_time_ns = 0
        self._total_frames: int | None = None
        # the last frame is credited only once the final report is in the bag too
        self._wait_for_report = '/efficiency/report' in topics
        self._report_recorded = False
        # where the run publishes its configuration (the bench runner does), no frame is credited
        # before that is in the bag: a latched message that a slow discovery brings late would
        # otherwise miss a short run's bag (the source waits for it a credit window at most)
        self._wait_for_config = wait_for_config and '/bench/config' in topics
        self._config_recorded = False
        self.enable_credits()
        for topic in topics:
            spec = TOPICS[topic]
            self.bag.add_topic(topic, spec.msg_type, _bag_qos(qos_spec(spec.qos, self.window)))
            callback = self._frame_callback(topic) if topic in self.credit_topics else self._other_callback(topic)
            # frames are taken a poll period's worth at a time; any other message takes the
            # waiting frames first, so that it goes into the bag after them, as it was sent
            polled = topic in self.credit_topics
            qos = qos_profile(spec.qos, self.window)
            sub = self.subscribe_serialized(message_class(spec.msg_type), topic, callback, qos, polled=polled)
            if polled:
                self._inputs.append(sub)

    def _frame_callback(self, topic: str) -> Any:
        def on_frame(raw: bytes) -> None:
            try:
                sequence, t0_s, _ = frame_header(raw)  # the samples go into the bag as they came
            except FrameError as exc:
                self.fail(f'{topic}: {exc}')
            stamp = round(t0_s * 1e9)
            self._sim_time_ns = max(self._sim_time_ns, stamp)
            self.bag.write(topic, stamp, raw)
            self._done[topic] = max(self._done[topic], sequence)
            self._credit()
            self._show(topic, raw)

        return on_frame

    def _other_callback(self, topic: str) -> Any:
        def on_message(raw: bytes) -> None:
            self.bag.write(topic, self._sim_time_ns, raw)
            if topic == '/bench/config':
                self._store_config(raw)
                self._config_recorded = True
                self._credit()
            elif topic == '/bench/end':
                from rclpy.serialization import deserialize_message

                self._total_frames = int(deserialize_message(raw, UInt64).data)
                self._credit()
            elif topic == '/efficiency/report':
                self._report_recorded = True
                self._credit()
            self._show(topic, raw)  # after the credit: the view's last burst does not delay the run's end

        return on_message

    def _show(self, topic: str, raw: bytes) -> None:
        """Hand the live view what it shows."""

        def show(view: LiveView) -> None:
            if topic in view.topics:
                view.frame(topic, raw)
            elif topic == '/efficiency':
                view.efficiency(raw)
            elif topic == '/efficiency/report':
                from rclpy.serialization import deserialize_message

                view.report(deserialize_message(raw, String).data)

        self._in_view(show)

    def _in_view(self, action: Callable[[LiveView], None]) -> None:
        """Do ``action`` with the live view, if there is one; a view that fails stops at once
        (no lingering for its viewer), and the recording goes on."""
        if self.view is None:
            return
        try:
            action(self.view)
        except Exception as exc:  # the view's, never the bag's
            self.get_logger().warning(f'live view stopped ({type(exc).__name__}: {exc}); the recording goes on')
            view, self.view = self.view, None
            with contextlib.suppress(Exception):
                view.stop(linger=False)

    def _store_config(self, raw: bytes) -> None:
        from rclpy.serialization import deserialize_message

        text = deserialize_message(raw, String).data
        try:
            json.loads(text)
        except ValueError:
            self.get_logger().warning('/bench/config is not JSON; stored as text')
        self.bag.set_custom_data('piezo_bench.config', text)

    def _credit(self) -> None:
        finished = min(self._done.values()) if self._done else -1
        is_last = self._total_frames is not None and finished >= self._total_frames - 1
        if self._wait_for_config and not self._config_recorded:
            return
        if is_last and self._wait_for_report and not self._report_recorded:
            finished -= 1
        if finished > self._credited:
            for seq in range(self._credited + 1, finished + 1):
                if (seq + 1) % self.split_frames == 0:
                    self.bag.split()  # frames up to seq are safe on disk from now on
            self._credited = finished
            self.last_sequence = finished
            self.send_credit(finished)
            if self._total_frames is not None and finished == self._total_frames - 1:
                self.beat_now()  # everything is in the bag: the runner waits for this heartbeat

    def close(self) -> None:
        # what arrived before the stop but waits for a poll or the executor goes into the bag too
        try:
            self.take_everything()
        finally:
            self.bag.close()
            if self.view is not None:  # after the bag: the final report went out to it first
                try:
                    self.view.stop()
                except Exception as exc:  # the bag is closed and whole: the view's end fails nothing
                    self.get_logger().warning(f'live view ended with an error ({type(exc).__name__}: {exc})')
        self.get_logger().info(f'bag closed: {self.bag.path}')


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
