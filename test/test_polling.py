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
    from piezo_bench.nodes.bench_node import BenchNode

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
    assert len(reader._polled) == 0


def test_the_transducer_stops_a_load_that_breaks_its_announced_law(
    context: Any, capfd: pytest.CaptureFixture[str]
) -> None:
    """The check of /load/current is polled: a wrong current still stops the transducer, naming the frame."""
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import String

    from piezo_bench.frames import Frame
    from piezo_bench.nodes.bench_node import BenchNode
    from piezo_bench.nodes.qos import latched_qos
    from piezo_bench.nodes.transducer import TransducerNode

    class WrongLoad(BenchNode):
        """Announces a 51.43 kOhm resistor, then returns twice its current."""

        def __init__(self) -> None:
            super().__init__('wrong_load', context=context)
            law = String(data='{"circuit": "resistive", "resistance_ohm": 51430.0}')
            self.create_publisher(String, '/load/law', latched_qos()).publish(law)
            self.force_pub = self.frame_publisher('/stack/force')
            self.current_pub = self.frame_publisher('/load/current')
            self.voltages: list[Frame] = []
            self.subscribe_frames('/stack/voltage', self.voltages.append)

    transducer, load = TransducerNode(context=context), WrongLoad()
    executor = EventsExecutor(context=context)
    executor.add_node(transducer)
    executor.add_node(load)
    try:
        _spin_until(executor, lambda: transducer.ready and load.ready)
        load.publish_frame(load.force_pub, Frame.of(0, 0.0, 1e-3, force_N=np.full(100, 1000.0)))
        _spin_until(executor, lambda: bool(load.voltages))
        assert load.voltages, 'the transducer published no voltage'
        wrong = 2.0 * load.voltages[0].channel('voltage_V') / 51430.0
        load.publish_frame(load.current_pub, Frame.of(0, 0.0, 1e-3, current_A=wrong))
        with pytest.raises(SystemExit):
            _spin_until(executor, lambda: False, timeout_s=5.0)
        assert transducer.exit_code == 1
        assert 'load current of frame 0 disagrees with its announced port law' in capfd.readouterr().err
    finally:
        executor.shutdown()
        transducer.destroy_node()
        load.destroy_node()


def test_this_rclpy_has_what_polled_inputs_use(context: Any) -> None:
    """Fails on an rclpy upgrade that moves the internals `PolledSubscriptions` relies on:
    the nodes would fall back to the slower public API (see nodes/polling.py)."""
    import rclpy

    from piezo_bench.nodes.polling import PolledSubscriptions, private_api_available

    node = rclpy.create_node('probe', context=context)
    try:
        assert private_api_available(node)
        assert PolledSubscriptions(node).private_api
    finally:
        node.destroy_node()


@pytest.mark.parametrize('private_api', [True, False])
def test_both_ways_of_polling_take_every_message_in_order_and_only_when_asked(context: Any, private_api: bool) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    from piezo_bench.nodes.polling import PolledSubscriptions
    from piezo_bench.nodes.qos import frame_qos

    reader = rclpy.create_node('polled_reader', context=context)
    writer = rclpy.create_node('polled_writer', context=context)
    polled = PolledSubscriptions(reader, private_api=private_api)
    got: list[bytes] = []
    polled.add(Float64, '/t/both', got.append, frame_qos(8))
    pub = writer.create_publisher(Float64, '/t/both', frame_qos(8))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(reader)
    try:
        _spin_until(executor, lambda: pub.get_subscription_count() > 0)
        for k in range(5):
            pub.publish(Float64(data=float(k)))
        _spin_until(executor, lambda: False, timeout_s=0.5)
        assert got == []  # nothing before take_all, either way
        polled.take_all()
        from rclpy.serialization import deserialize_message

        assert [deserialize_message(raw, Float64).data for raw in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
    finally:
        executor.shutdown()
        polled.destroy()
        reader.destroy_node()
        writer.destroy_node()
    assert len(polled) == 0
