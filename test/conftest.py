"""Shared fixtures: a private ROS domain and log folder for every test that starts nodes."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator
from pathlib import Path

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
