"""The live view at protocol level: a foxglove.sdk.v1 WebSocket client during real node-bench runs,
the exported MCAP read back with the mcap library, and the shipped layout."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import struct
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from piezo_bench.bag import read_frame_topics
from piezo_bench.contract import TOPICS
from piezo_bench.foxglove_view import CIRCUIT_TOPICS, DEFAULT_TOPICS, json_schema, schemas

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _cli(*args: str, env: dict[str, str]) -> subprocess.Popen[str]:
    command = [sys.executable, '-m', 'piezo_bench.bench.cli', *args]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


async def _watch(port: int, keep: int | None = None) -> dict[str, Any]:
    """Connect (retrying while the bench starts), subscribe every channel, collect until the
    server closes; ``keep``: hang up after that many messages instead."""
    import websockets

    for _ in range(600):
        try:
            ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'])
            break
        except OSError:
            await asyncio.sleep(0.05)
    else:
        raise AssertionError(f'no live view on port {port}')
    seen: dict[str, Any] = {'info': None, 'channels': {}, 'messages': {}}
    by_id: dict[int, str] = {}
    try:
        while keep is None or sum(len(v) for v in seen['messages'].values()) < keep:
            data = await asyncio.wait_for(ws.recv(), 60)
            if isinstance(data, str):
                message = json.loads(data)
                if message['op'] == 'serverInfo':
                    seen['info'] = message
                elif message['op'] == 'advertise':
                    for channel in message['channels']:
                        by_id[channel['id']] = channel['topic']
                        seen['channels'][channel['topic']] = channel
                    subscriptions = [{'id': c['id'], 'channelId': c['id']} for c in message['channels']]
                    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))
            elif data[0] == 1:  # message data: subscription id, log time, payload
                subscription, log_time = struct.unpack_from('<IQ', data, 1)
                seen['messages'].setdefault(by_id[subscription], []).append((log_time, json.loads(data[13:])))
    except websockets.ConnectionClosed:
        pass
    finally:
        await ws.close()
    return seen


@pytest.mark.parametrize('engine', ['nodes', 'composed'])
def test_a_client_sees_the_run_live_with_the_bags_values(ros_env: dict[str, str], tmp_path: Path, engine: str) -> None:
    """The recorder serves the view: its own process (nodes), or a component of the one process."""
    port = _free_port()
    bag = tmp_path / 'bag'
    # paced to the wall clock: the client subscribes while the run goes, however late it
    # connects on a loaded machine (unpaced, 5 s of road can pass before it has subscribed)
    args = ('--duration-s', '5', '--real-time', '--live', '--live-port', str(port), '--bag', str(bag))
    args += ('--engine', engine)
    run = _cli('run', 'road', *args, env=ros_env)
    seen = asyncio.run(_watch(port))
    out, err = run.communicate(timeout=120)
    assert run.returncode == 0, err
    assert seen['info']['op'] == 'serverInfo'
    assert set(seen['channels']) == set(schemas(DEFAULT_TOPICS))
    for topic, channel in seen['channels'].items():
        assert channel['encoding'] == 'json'
        assert json.loads(channel['schema']) == json_schema(topic), topic
    frames = read_frame_topics(bag)
    for topic in DEFAULT_TOPICS:
        received = seen['messages'][topic]
        assert len(received) > 100, topic  # 50 of the 1000 samples a second of sim time
        recorded = {f.sequence: f for f in frames[topic]}
        for log_time, message in received:
            index = round(message['sim_time_s'] * 1000)
            frame = recorded[index // 100]
            assert log_time == round(message['sim_time_s'] * 1e9)
            for name in frame.channels:
                assert message[name] == float(frame.channel(name)[index % 100]), (topic, name, index)
    (report,) = [m for _, m in seen['messages']['/efficiency/report']]
    assert report['ideal']['P_ele_W'] > 0.0
    assert seen['messages']['/view/hysteresis']
    assert 'live view' not in out


def test_a_client_that_drops_mid_run_changes_nothing(ros_env: dict[str, str], tmp_path: Path) -> None:
    port = _free_port()
    args = ['run', 'road', '--duration-s', '20', '--seed', '3']
    live = _cli(*args, '--live', '--live-port', str(port), '--report-json', str(tmp_path / 'live.json'), env=ros_env)
    seen = asyncio.run(_watch(port, keep=50))  # hangs up after 50 messages
    assert live.wait(timeout=120) == 0
    assert sum(len(v) for v in seen['messages'].values()) >= 50
    plain = _cli(*args, '--report-json', str(tmp_path / 'plain.json'), env=ros_env)
    assert plain.wait(timeout=120) == 0
    with_live, without = (json.loads((tmp_path / f'{n}.json').read_text()) for n in ('live', 'plain'))
    for part in ('ideal', 'measured', 'energy_balance'):
        assert with_live[part] == without[part], part


def test_the_foxglove_export_reads_back_crc_checked(ros_env: dict[str, str], tmp_path: Path) -> None:
    from mcap.reader import make_reader

    bag, out = tmp_path / 'bag', tmp_path / 'run.mcap'
    assert _cli('run', 'road', '--duration-s', '2', '--bag', str(bag), env=ros_env).wait(timeout=120) == 0
    export = _cli('export', str(bag), '--foxglove', str(out), env=ros_env)
    assert export.wait(timeout=120) == 0, export.communicate()[1]
    with out.open('rb') as f:
        reader = make_reader(f, validate_crcs=True)
        counts: dict[str, int] = {}
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            json.loads(message.data)
        summary = reader.get_summary()
        assert summary is not None
        by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    frame_topics = [t for t in read_frame_topics(bag) if TOPICS[t].is_frame]  # not the one-sample laws
    assert set(counts) == set(schemas(frame_topics))
    for topic in frame_topics:
        assert counts[topic] == 2001, topic  # every sample of the 2 s run
        assert json.loads(by_topic[topic].data) == json_schema(topic)
        assert by_topic[topic].encoding == 'jsonschema'
    assert counts['/view/hysteresis'] == 2001
    assert counts['/efficiency/report'] == 1


def _one_line_error(proc: subprocess.Popen[str], *, alone: bool = True) -> str:
    """The error line of a command that failed with status 2; ``alone``: it is all of stderr
    (a node's own stderr also holds its ROS log lines)."""
    _, err = proc.communicate(timeout=120)
    lines = [line for line in err.splitlines() if ': error: ' in line]
    assert proc.returncode == 2, err
    assert 'Traceback' not in err, err
    if alone:
        assert err.strip().splitlines() == lines[-1:], err
    return lines[-1]


def test_bad_input_is_named(ros_env: dict[str, str], tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        busy = ('run', 'utm', '--duration-s', '1', '--live', '--live-port', str(port))
        bag = ('--bag', str(tmp_path / 'busy'))
        for host, extra in (('live_view', ()), ('recorder', bag), ('composed', ('--engine', 'composed', *bag))):
            line = _one_line_error(_cli(*busy, *extra, env=ros_env))
            assert line.startswith(f'piezo-bench: error: node {host} (pid ') or host == 'composed', line
            assert line.endswith(f'cannot serve the live view on 127.0.0.1:{port}: the port is in use'), line
    for topics, error in (
        ('[/stack/force,/nope]', 'not frame topics of the bench: /nope'),
        ('[]', 'name at least one frame topic to show'),
    ):
        node = subprocess.Popen(
            [sys.executable, '-m', 'piezo_bench.nodes.live_view', '--ros-args', '-p', f'topics:={topics}'],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert _one_line_error(node, alone=False) == f'live_view: error: parameter topics: {error}'
    from piezo_bench.bag import SplitBagWriter

    empty = SplitBagWriter(tmp_path / 'empty')
    empty.close()
    line = _one_line_error(_cli('export', str(tmp_path / 'empty'), '--foxglove', str(tmp_path / 'x.mcap'), env=ros_env))
    assert line.startswith(f'piezo-bench: error: {tmp_path / "empty"}: records no frames of the bench'), line
    line = _one_line_error(_cli('run', 'road', '--engine', 'inprocess', '--live', env=ros_env))
    assert line == 'piezo-bench: error: --live is a node of the node bench: it needs --engine nodes or composed'


def test_the_shipped_layout_plots_channels_the_live_view_serves() -> None:
    layout = json.loads((REPO / 'config' / 'foxglove_layout.json').read_text())
    channels = schemas((*DEFAULT_TOPICS, *CIRCUIT_TOPICS))

    def leaves(tree: Any) -> list[str]:
        return [tree] if isinstance(tree, str) else leaves(tree['first']) + leaves(tree['second'])

    assert sorted(leaves(layout['layout'])) == sorted(layout['configById'])
    for panel in layout['configById'].values():
        paths = [p['value'] for p in panel['paths']] + ([panel['xAxisPath']['value']] if 'xAxisPath' in panel else [])
        for path in paths:
            channel, _, field = path.rpartition('.')
            assert field in channels[channel]['properties'], path
    plotted = {p['value'] for panel in layout['configById'].values() for p in panel['paths']}
    for wanted in ('/stack/force.force_N', '/stack/motion.displacement_m', '/stack/voltage.voltage_V',
                   '/load/current.current_A', '/view/hysteresis.voltage_V', '/view/efficiency.eta_NP'):  # fmt: skip
        assert wanted in plotted


@pytest.mark.parametrize('topic', DEFAULT_TOPICS)
def test_every_contract_channel_is_in_its_schema(topic: str) -> None:
    from piezo_bench.contract import TOPICS

    properties = json_schema(topic)['properties']
    assert {c.name: c.unit for c in TOPICS[topic].channels} == {
        k: v['description'] for k, v in properties.items() if k != 'sim_time_s'
    }


@pytest.mark.parametrize(('t0_s', 'step'), [(0.0, 1), (0.0, 20), (0.137, 20), (0.05, 7)])
def test_display_samples_stay_on_the_runs_grid_and_a_limit_only_cuts_the_tail(t0_s: float, step: int) -> None:
    import numpy as np

    from piezo_bench.foxglove_view import sample_count, samples
    from piezo_bench.frames import Frame

    frame = Frame(3, t0_s, 1e-3, ('force_N',), np.arange(100.0)[None, :])
    every = samples(frame, step)
    assert len(every) == sample_count(frame, step)
    assert all(round(t / 1e6) % step == 0 for t, _ in every)  # every step-th sample of the run
    for limit in (0, 1, 3, 1000):
        assert samples(frame, step, limit=limit) == every[:limit]


@contextlib.contextmanager
def _force_view(
    monkeypatch: pytest.MonkeyPatch, display_rate_hz: float, max_rate_hz: float, keep: int
) -> Iterator[tuple[Any, dict[str, Any]]]:
    """An in-process live view of ``/stack/force`` that sends no burst but those asked for, and
    a test client that has subscribed; yields the view and what the client got, complete once
    it has ``keep`` messages (waited for before the view stops: no race with the stop)."""
    import logging
    import threading
    import time

    from piezo_bench.nodes import live_view

    monkeypatch.setattr(live_view, 'SEND_PERIOD_S', 3600.0)
    port = _free_port()
    view = live_view.LiveView('127.0.0.1', port, ['/stack/force'], display_rate_hz, max_rate_hz, logging.getLogger())
    got: dict[str, Any] = {}
    client = threading.Thread(target=lambda: got.update(asyncio.run(_watch(port, keep=keep))))
    client.start()
    try:
        deadline = time.monotonic() + 60.0
        while not view.channels['/stack/force'].base.has_sinks():
            assert time.monotonic() < deadline, 'the test client never subscribed'
            time.sleep(0.01)
        yield view, got
        client.join(60)
    finally:
        view.stop()
        client.join(30)


def _force_frame(sequence: int, n_samples: int) -> bytes:
    """Frame ``sequence`` of a 1 kHz force that counts its samples: sample k of the run is k N."""
    import numpy as np

    from piezo_bench.frames import Frame, encode_cdr

    values = np.arange(n_samples, dtype=np.float64)[None, :] + n_samples * sequence
    return encode_cdr(Frame(sequence, sequence * n_samples * 1e-3, 1e-3, ('force_N',), values))


def test_messages_go_out_in_bursts_and_the_report_after_them(monkeypatch: pytest.MonkeyPatch) -> None:
    """What the view is handed waits for the next burst (one wake-up of the server and the
    viewer for many messages); the final report sends what waits first, then itself."""
    with _force_view(monkeypatch, 1000.0, 1e6, keep=31) as (view, got):
        for sequence in range(3):
            view.frame('/stack/force', _force_frame(sequence, 10))
        view.send_if_due()
        assert view.waiting == 3  # the frames, not yet shown
        view.report(json.dumps({'done': True}))
        assert view.waiting == 0
    forces = [m['force_N'] for _, m in got['messages']['/stack/force']]
    assert forces == [float(k) for k in range(30)]
    assert got['messages']['/efficiency/report'] == [(29_000_000, {'done': True})]  # the last sample's time


def test_a_fast_run_shows_its_samples_evenly_within_the_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    """A burst of more display samples than the channel may send shows every k-th of the run,
    k the least that fits, across all its frames (not the first ones and then nothing)."""
    # 1 kHz frames shown at 100 Hz: 20 frames of 100 samples make 200 display samples
    with _force_view(monkeypatch, 100.0, 50.0, keep=35) as (view, got):
        budget = view._budgets['/stack/force']
        budget.tokens, budget.rate_hz = 37.0, 0.0  # this burst may send 37 messages
        for sequence in range(20):
            view.frame('/stack/force', _force_frame(sequence, 100))
        view.report('{}')
    forces = [m['force_N'] for _, m in got['messages']['/stack/force']]
    # 200 display samples (every 10th) do not fit 37; every 6th of them (every 60th sample), 34, do
    assert forces == [float(k) for k in range(0, 2000, 60)]
    assert forces[-1] == 1980.0  # the whole run, not its first frames
