"""Shared fixtures: a private ROS domain and log folder for every test that starts nodes, and a latched-topic reader."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# Domains 120-229 for tests (the runner picks 1-100 by default); one per test, spread by pid
# so that two test sessions on one machine do not meet.
_DOMAINS = itertools.cycle(range(120 + (os.getpid() % 11) * 10, 230))


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    """Environment for node processes: own domain, localhost discovery, temporary logs."""
    domain = next(_DOMAINS)
    log_dir = tmp_path / 'ros_log'
    log_dir.mkdir()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_LOG_DIR', str(log_dir))
    monkeypatch.setenv('HOME', os.environ.get('HOME', str(tmp_path)))
    return dict(os.environ)


def read_latched(
    env: dict[str, str],
    command: list[str],
    topic: str,
    msg_type: Any,
    *,
    cwd: Path | None = None,
    keep_running_s: float = 0.0,
) -> tuple[Any, subprocess.Popen[bytes], str]:
    """Start a node by ``command``, read the first message it latches on ``topic``, then stop it.

    ``keep_running_s``: the node must still be running that long after it latched. Returns the
    message, the ended process (its ``returncode``) and what it printed.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    proc = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        reader = rclpy.create_node('latched_reader', context=context)
        got: list[Any] = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reader.create_subscription(msg_type, topic, got.append, qos)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(reader)
        deadline = time.monotonic() + 60.0
        while not got and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        reader.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        still_running = proc.poll() is None
        if still_running and keep_running_s > 0.0:
            time.sleep(keep_running_s)
            still_running = proc.poll() is None
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=30)[0].decode(errors='replace')
    assert got, f'no {topic} from {command[0]}: {output[-800:]}'
    assert still_running, f'{command[0]} stopped by itself: {output[-800:]}'
    return got[0], proc, output
