"""The topic contract holds: the README's table is made from it, and a real run's traffic keeps it."""

from __future__ import annotations

import ast
import os
import re
from pathlib import Path

import pytest

from piezo_bench.bag import read_frame_topics
from piezo_bench.bench.runner import PIPELINES, BenchRunner
from piezo_bench.bench.scenario import RunConfig
from piezo_bench.contract import (
    DEFAULT_RECORDED,
    EXPORT_COLUMNS,
    FRAME_TOPICS,
    REPLAYABLE,
    TOPICS,
    frame_topics_of,
    inputs_of,
    markdown_table,
    ports_of,
)

REPO = Path(__file__).resolve().parents[1]


def test_the_readme_topic_table_is_the_contracts() -> None:
    readme = (REPO / 'README.md').read_text()
    table = re.search(r'<!-- topics:[^\n]*-->\n(.*?)\n<!-- /topics -->', readme, re.S)
    assert table is not None, 'README.md has no <!-- topics --> table'
    assert table.group(1) == markdown_table()


def test_every_talker_is_a_node_of_the_package_or_the_runner() -> None:
    tree = ast.parse((REPO / 'setup.py').read_text())
    nodes = next(
        ast.literal_eval(n.value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Assign) and any(getattr(t, 'id', '') == 'NODES' for t in n.targets)
    )
    talkers = {name for t in TOPICS.values() for name in (*t.publishers, *t.readers)}
    assert talkers - set(nodes) == {'runner'}


def test_what_is_derived_from_the_contract() -> None:
    assert inputs_of('daq') == ('/stack/force', '/stack/motion', '/stack/voltage', '/load/current')
    assert REPLAYABLE == ('/road/height', '/stack/force')
    assert '/bench/credit' not in DEFAULT_RECORDED
    assert '/bench/heartbeat' not in DEFAULT_RECORDED
    circuit = {'/stack/circuit', '/harvester/storage'}  # published only with an interface circuit
    assert {name for name in FRAME_TOPICS if TOPICS[name].circuit_only} == circuit
    # the transducer reads the UTM's force; on a road it closes the strut force and publishes it
    utm_published, utm_read = ports_of('transducer', PIPELINES['utm'])
    road_published, road_read = ports_of('transducer', PIPELINES['road'])
    assert '/stack/force' in utm_read - utm_published
    assert '/stack/force' in road_published - road_read
    assert {'/strut/drive', '/strut/law'} <= road_read
    road_only = {'/road/height', '/car/state', '/strut/drive'}
    assert set(frame_topics_of(PIPELINES['utm'])) == set(FRAME_TOPICS) - {*road_only, *circuit}
    assert set(frame_topics_of(PIPELINES['road'])) == set(FRAME_TOPICS) - circuit
    assert set(frame_topics_of(PIPELINES['road'], circuit=True)) == set(FRAME_TOPICS)
    assert inputs_of('harvester') == ('/stack/voltage',)
    assert inputs_of('harvester', circuit=True) == ('/stack/voltage', '/stack/circuit')
    for column, (topic, channel) in EXPORT_COLUMNS.items():
        assert channel in TOPICS[topic].channel_names, column


@pytest.mark.parametrize(('scenario', 'source'), [('road', None), ('road', 'player'), ('utm', None), ('utm', 'player')])
def test_an_outside_transducer_is_held_to_its_ports_in_runs_and_replays(
    tmp_path: Path, scenario: str, source: str | None
) -> None:
    """On a road the transducer publishes the strut force, at the UTM it reads the force; a
    replay's player stands in for the source and does not change which."""
    runner = BenchRunner(scenario, {}, source=source, external=('transducer',), total_frames=10, log_dir=tmp_path)
    frames, latched, inputs = runner.external_ports('transducer')
    assert ('/stack/force' in frames) is (scenario == 'road')
    assert ('/stack/force' in inputs) is (scenario == 'utm')
    assert ('/strut/drive' in inputs) is (scenario == 'road')
    assert ('/stack/law' in latched) is (scenario == 'road')  # the car reads it
    assert {'/stack/motion', '/stack/voltage', '/stack/energy'} <= set(frames)


@pytest.mark.parametrize('circuit', [None, 'sshi_parallel'])
def test_a_recorded_run_carries_the_contracts_channels(
    ros_env: dict[str, str], tmp_path: Path, circuit: str | None
) -> None:
    """Every frame topic a road run records holds exactly the channels the contract names."""
    config = RunConfig(scenario='road', duration_s=1.0, circuit=circuit)
    bag = tmp_path / 'bag'
    BenchRunner(
        'road',
        config.node_overrides(),
        bag=bag,
        domain_id=int(os.environ['ROS_DOMAIN_ID']),
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
    ).run()
    frames = read_frame_topics(bag)
    published = {name for name in FRAME_TOPICS if circuit or not TOPICS[name].circuit_only}
    laws = {name for name, t in TOPICS.items() if t.qos == 'latched' and t.channels}  # one-sample frames
    assert laws == {'/stack/law', '/strut/law'}
    assert set(frames) == {*published, *laws}
    for topic, items in frames.items():
        assert {f.channels for f in items} == {TOPICS[topic].channel_names}, topic


def _graph_of(
    domain: int, expected: dict[str, tuple[set[str], set[str]]], timeout_s: float = 20.0
) -> dict[str, tuple[set[str], set[str]]]:
    """(topics published, topics subscribed) of each node of ``expected``, as the ROS graph of
    ``domain`` shows them: the first view that equals ``expected`` (nodes make a circuit's
    topics when /load/law arrives), else the last one, at ``timeout_s``."""
    import time

    import rclpy
    from rclpy.context import Context

    from piezo_bench.bench.graph import environment

    ros_own = {'/rosout', '/parameter_events'}
    context = Context()
    with environment({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}):
        rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('contract_graph_probe', context=context)

    def snapshot() -> dict[str, tuple[set[str], set[str]]]:
        return {
            name: (
                {t for t, _ in node.get_publisher_names_and_types_by_node(name, '/')} - ros_own,
                {t for t, _ in node.get_subscriber_names_and_types_by_node(name, '/')} - ros_own,
            )
            for name in expected
        }

    try:
        deadline = time.monotonic() + timeout_s
        seen: dict[str, tuple[set[str], set[str]]] = {}
        while time.monotonic() < deadline and seen != expected:
            present = {name for name, _ in node.get_node_names_and_namespaces()}
            seen = snapshot() if set(expected) <= present else {}
            time.sleep(0.1)
        return seen
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('recorded', [True, False], ids=['recorded', 'live-view-node'])
def test_every_node_publishes_and_reads_what_the_contract_says(
    ros_env: dict[str, str], tmp_path: Path, recorded: bool
) -> None:
    """The ROS graph of a running bench (road, a circuit, a live view; recorded, or not: then the
    live view is a node of its own) against the contract: each node's publishers and
    subscriptions are exactly the topics the contract lists it on."""
    import socket
    import threading

    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        port = probe.getsockname()[1]
    config = RunConfig(scenario='road', duration_s=4.0, circuit='bridge', real_time=True)
    domain = int(os.environ['ROS_DOMAIN_ID'])
    runner = BenchRunner(
        'road',
        config.node_overrides(),
        bag=tmp_path / 'bag' if recorded else None,
        domain_id=domain,
        log_dir=tmp_path / 'logs',
        total_frames=config.total_frames(),
        live={'host': '127.0.0.1', 'port': port},
    )
    done: list[object] = []

    def run() -> None:
        try:
            done.append(runner.run())
        except BaseException as exc:  # the test names it, not a 'did not end'
            done.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    names = sorted({*PIPELINES['road'], 'recorder' if recorded else 'live_view'})
    expected = {name: ports_of(name, names) for name in names}
    try:
        graph = _graph_of(domain, expected)
    finally:
        thread.join(120)
    assert done, 'the run did not end'
    if isinstance(done[0], BaseException):
        raise done[0]
    assert ('live_view' in {n.name for n in runner.nodes}) is not recorded  # a recorder serves the view itself
    for name in names:
        assert graph.get(name, (None,))[0] == expected[name][0], f'{name} publishes'
        assert graph.get(name, (None, None))[1] == expected[name][1], f'{name} reads'
