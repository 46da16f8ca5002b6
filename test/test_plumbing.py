"""Polled inputs: kept from the executor, taken in order by take_polled, before each event-driven frame."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest


@pytest.fixture
def context(ros_env: dict[str, str]) -> Iterator[Any]:
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _spin_until(executor: Any, done: Callable[[], bool], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_polled_frames_wait_for_take_polled_and_come_in_order(context: Any) -> None:
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter

    from piezo_bench.frames import Frame
    from piezo_bench.nodes.plumbing import BenchNode

    class Reader(BenchNode):
        def __init__(self) -> None:
            # a poll period far beyond the test: only take_polled and event-driven frames take
            super().__init__('reader', context=context, parameter_overrides=[Parameter('poll_period_s', value=1.0)])
            self.log: list[tuple[str, int]] = []
            self.subscribe_frames('/t/polled', lambda f: self.log.append(('polled', f.sequence)), polled=True)
            self.subscribe_frames('/t/event', lambda f: self.log.append(('event', f.sequence)))

    class Writer(BenchNode):
        def __init__(self) -> None:
            super().__init__('writer', context=context)
            self.polled_pub = self.frame_publisher('/t/polled')
            self.event_pub = self.frame_publisher('/t/event')

    reader, writer = Reader(), Writer()
    executor = EventsExecutor(context=context)
    executor.add_node(reader)
    try:
        _spin_until(executor, lambda: reader.ready and writer.polled_pub.get_subscription_count() > 0)
        assert reader.ready
        frames = [Frame.of(k, 0.1 * k, 1e-3, x=np.full(100, float(k))) for k in range(5)]
        for frame in frames:
            writer.publish_frame(writer.polled_pub, frame)
        _spin_until(executor, lambda: False, timeout_s=0.5)
        assert reader.log == [], 'the executor delivered a polled frame'

        reader.take_polled()
        assert reader.log == [('polled', k) for k in range(5)]

        for frame in frames[:2]:
            writer.publish_frame(writer.polled_pub, frame)
        time.sleep(0.2)  # both in the reader's middleware queue before the event frame comes
        writer.publish_frame(writer.event_pub, frames[0])
        _spin_until(executor, lambda: ('event', 0) in reader.log)
        assert reader.log[5:] == [('polled', 0), ('polled', 1), ('event', 0)]
    finally:
        executor.shutdown()
        reader.destroy_node()  # destroys the polled subscription too
        writer.destroy_node()
    assert reader._polled == []
