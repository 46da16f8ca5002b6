"""The runner's own ROS node: it watches heartbeats, gives the go signal, takes the final report.

It does not read the per-frame credits: every message it takes costs. rclpy reads the
discovery range only from the environment, when the node's context and participant are
made, so the runner's settings are put into ``os.environ`` for exactly that and restored at
once; the node processes get theirs in their own environment.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from typing import Any

import rclpy
from diagnostic_msgs.msg import KeyValue
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool, Float64MultiArray, String

from ..boundary import ContractError, FrameCheck
from ..nodes.qos import topic_qos

__all__ = ['BenchGraph', 'environment']


@contextlib.contextmanager
def environment(settings: dict[str, str]) -> Iterator[None]:
    """``settings`` in ``os.environ`` inside the block, the caller's environment after it."""
    saved = {key: os.environ.get(key) for key in settings}
    os.environ.update(settings)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


class BenchGraph:
    """The runner's node: heartbeats (liveness, last frame per node), the go signal, the report."""

    #: what of the run's environment rclpy and Fast DDS read when the node is made
    ENVIRONMENT = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE')

    def __init__(self, domain_id: int, config_json: str, run_environment: dict[str, str]) -> None:
        self.context = Context()
        with environment({k: run_environment[k] for k in self.ENVIRONMENT if k in run_environment}):
            rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node('piezo_bench_runner', context=self.context)
        self.ready: dict[str, bool] = {}
        self.sequence: dict[str, int] = {}
        self.report: dict[str, Any] | None = None
        self.violation: str | None = None  # the first contract violation of an outside node
        self.node.create_subscription(KeyValue, '/bench/heartbeat', self._on_heartbeat, topic_qos('/bench/heartbeat'))
        self.node.create_subscription(String, '/efficiency/report', self._on_report, topic_qos('/efficiency/report'))
        self._start_pub = self.node.create_publisher(Bool, '/bench/start', topic_qos('/bench/start'))
        self._config_pub = self.node.create_publisher(String, '/bench/config', topic_qos('/bench/config'))
        self._config_pub.publish(String(data=config_json))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_heartbeat(self, msg: Any) -> None:
        ready, _, seq = msg.value.partition(' ')
        self.ready[msg.key] = ready == '1'
        with contextlib.suppress(ValueError):
            self.sequence[msg.key] = max(self.sequence.get(msg.key, -1), int(seq))

    def check_frames(self, node: str, topic: str, check: FrameCheck, window: int) -> None:
        """Read ``topic`` of the outside node ``node`` and hold each frame to ``check``;
        its last good frame is the node's progress."""

        def on_frame(raw: bytes) -> None:
            if self.violation is not None:
                return
            try:
                check.check(raw)
            except ContractError as exc:
                self.violation = f'external node {node}: {topic}: {exc}'
                return
            self.sequence[node] = max(self.sequence.get(node, -1), check.last_sequence)

        self.node.create_subscription(Float64MultiArray, topic, on_frame, topic_qos(topic, window), raw=True)

    def missing_ports(
        self, node: str, outputs: tuple[str, ...], latched: tuple[str, ...], inputs: tuple[str, ...]
    ) -> list[str]:
        """What the graph does not show yet of an outside node: it, its publishers, its subscriptions."""
        if node not in self.node.get_node_names():
            return [f'no node named {node}']
        missing = [
            f'it does not publish {topic}'
            for topic in (*outputs, *latched)
            if not any(e.node_name == node for e in self.node.get_publishers_info_by_topic(topic))
        ]
        missing += [
            f'it does not subscribe {topic}'
            for topic in inputs
            if not any(e.node_name == node for e in self.node.get_subscriptions_info_by_topic(topic))
        ]
        return missing

    def _on_report(self, msg: Any) -> None:
        self.report = json.loads(msg.data)

    def start(self) -> None:
        self._start_pub.publish(Bool(data=True))

    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
