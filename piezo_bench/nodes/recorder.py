"""recorder: every bench topic into a rosbag2 bag (MCAP by default), crash-safe.

Messages are taken serialized (no Python message objects) and written with the sim time
of their frame, with the QoS their publishers offer. The run's configuration (the latched
``/bench/config``) goes into the bag both as that topic and as the bag's ``custom_data``.
The bag is split every ``split_frames`` frames: what was written before a SIGKILL stays
readable; SIGINT, SIGTERM or an error in this node close the bag cleanly.
"""

from __future__ import annotations

import json
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, Float64MultiArray, String, UInt64

from .. import __version__
from ..bag import BagError, SplitBagWriter
from ..frames import FrameError, frame_header
from .plumbing import FRAME_TOPICS, TOPICS, BenchNode, NodeStartupError, event_qos, frame_qos, latched_qos, run_node

__all__ = ['RecorderNode', 'main']

_TYPES = {
    'std_msgs/msg/Float64MultiArray': Float64MultiArray,
    'std_msgs/msg/Float64': Float64,
    'std_msgs/msg/String': String,
    'std_msgs/msg/Bool': Bool,
    'std_msgs/msg/UInt64': UInt64,
    'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray,
    'diagnostic_msgs/msg/KeyValue': KeyValue,
    'rosgraph_msgs/msg/Clock': Clock,
}
_LATCHED = ('/load/law', '/stack/law', '/efficiency/report', '/bench/config', '/bench/start', '/bench/end')
_EVENTS = ('/bench/credit', '/bench/heartbeat')
_ZERO = QosTime(sec=0, nsec=0)
_INFINITE = QosTime(sec=2147483647, nsec=4294967295)


def _bag_qos(depth: int, reliable: bool, transient_local: bool) -> list[Qos]:
    return [
        Qos(
            history=QosHistory.KEEP_LAST,
            depth=depth,
            reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
            durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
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
        default_topics = [t for t in TOPICS if t not in _EVENTS]  # the runner's plumbing is left out
        topics = [str(t) for t in self._declare('topics', default_topics, 'topics to record')]
        credit = [str(t) for t in self._declare('credit_topics', list(FRAME_TOPICS), 'frame topics a frame needs')]
        if not bag_path:
            raise NodeStartupError('parameter bag_path is required')
        unknown = [t for t in topics if t not in TOPICS]
        if unknown:
            raise NodeStartupError(f'parameter topics: not bench topics: {", ".join(unknown)}')
        try:
            self.bag = SplitBagWriter(bag_path, storage)
        except BagError as exc:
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
        self.enable_credits()
        for topic in topics:
            msgtype = TOPICS[topic][0]
            if topic in FRAME_TOPICS:
                qos, bag_qos = frame_qos(self.window), _bag_qos(max(2 * self.window, 8), True, True)
            elif topic in _LATCHED:
                qos, bag_qos = latched_qos(), _bag_qos(1, True, True)
            elif topic in _EVENTS:
                qos, bag_qos = event_qos(), _bag_qos(64, True, False)
            else:
                qos, bag_qos = 10, _bag_qos(10, True, False)
            self.bag.add_topic(topic, msgtype, bag_qos)
            callback = self._frame_callback(topic) if topic in self.credit_topics else self._other_callback(topic)
            # frames are taken a poll period's worth at a time; any other message takes the
            # waiting frames first, so that it goes into the bag after them, as it was sent
            polled = topic in self.credit_topics
            sub = self.subscribe_serialized(_TYPES[msgtype], topic, callback, qos, polled=polled)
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

        return on_frame

    def _other_callback(self, topic: str) -> Any:
        def on_message(raw: bytes) -> None:
            self.bag.write(topic, self._sim_time_ns, raw)
            if topic == '/bench/config':
                self._store_config(raw)
            elif topic == '/bench/end':
                from rclpy.serialization import deserialize_message

                self._total_frames = int(deserialize_message(raw, UInt64).data)
                self._credit()
            elif topic == '/efficiency/report':
                self._report_recorded = True
                self._credit()

        return on_message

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
        self.bag.close()
        self.get_logger().info(f'bag closed: {self.bag.path}')


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
