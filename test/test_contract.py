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
    assert set(frame_topics_of(PIPELINES['utm'])) == set(FRAME_TOPICS) - {'/road/height', '/car/state', *circuit}
    assert set(frame_topics_of(PIPELINES['road'])) == set(FRAME_TOPICS) - circuit
    assert set(frame_topics_of(PIPELINES['road'], circuit=True)) == set(FRAME_TOPICS)
    assert inputs_of('harvester') == ('/stack/voltage',)
    assert inputs_of('harvester', circuit=True) == ('/stack/voltage', '/stack/circuit')
    for column, (topic, channel) in EXPORT_COLUMNS.items():
        assert channel in TOPICS[topic].channel_names, column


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
    assert set(frames) == {*published, '/stack/law'}
    for topic, items in frames.items():
        assert {f.channels for f in items} == {TOPICS[topic].channel_names}, topic
