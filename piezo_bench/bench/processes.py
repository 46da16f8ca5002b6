"""The node processes of a bench run: how a node is started, watched and stopped.

`node_command` says how a node starts here (this interpreter, the node module, its ROS
arguments); `NodeProcess` is one started node (by its command, or forked from a preloaded
interpreter, `piezo_bench.bench.forkserver`) with its log file, its CPU time from ``/proc``
and a stop that escalates SIGINT, SIGTERM, SIGKILL, to its own PID only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from .forkserver import ForkedProcess, ForkServer
from .logs import log_lines

__all__ = ['NodeProcess', 'composed_command', 'node_command', 'param_text', 'write_parameters_file']


def param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(param_text(v) for v in value) + ']'
    if isinstance(value, str):  # a YAML string: 'true', '1e3' or a token of digits stay strings
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def node_command(
    name: str, params_file: Path | None, overrides: dict[str, Any], program: list[str] | None = None
) -> list[str]:
    """How a node is started here: this interpreter, the node module (or ``program``), its ROS arguments."""
    cmd = [*(program or [sys.executable, '-m', f'piezo_bench.nodes.{name}']), '--ros-args']
    if params_file is not None:
        cmd += ['--params-file', str(params_file)]
    for key, value in overrides.items():
        cmd += ['-p', f'{key}:={param_text(value)}']
    return cmd


def composed_command(names: list[str], params_files: list[Path]) -> list[str]:
    """How the composed process hosting the nodes ``names`` starts (`piezo_bench.nodes.composed`).
    The parameters files come in order, later ones overriding; a ``-p`` would reach every node."""
    cmd = [sys.executable, '-m', 'piezo_bench.nodes.composed', *names, '--ros-args']
    for path in params_files:
        cmd += ['--params-file', str(path)]
    return cmd


def write_parameters_file(path: Path, parameters: dict[str, dict[str, Any]]) -> Path:
    """A ROS 2 parameters file with one section per node: ``{node: {name: value}}``, dotted
    names nested as the file's layout has them (``road.seed`` under ``road:``), except under
    a name that is a parameter itself (the recorder's ``live`` and ``live.port``): there the
    dotted name is the key, which ROS reads as the same parameter."""
    import yaml

    def nested(flat: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in flat.items():
            *parents, leaf = key.split('.')
            if any('.'.join(parents[: k + 1]) in flat for k in range(len(parents))):
                out[key] = list(value) if isinstance(value, tuple) else value
                continue
            level = out
            for part in parents:
                level = level.setdefault(part, {})
            level[leaf] = list(value) if isinstance(value, tuple) else value
        return out

    class QuotingDumper(yaml.SafeDumper):
        """Every string quoted: ROS reads a bare ``1e5``, ``inf`` or ``true`` as a number or a bool."""

    QuotingDumper.add_representer(
        str, lambda dumper, text: dumper.represent_scalar('tag:yaml.org,2002:str', text, style="'")
    )
    sections = {node: {'ros__parameters': nested(flat)} for node, flat in parameters.items()}
    path.write_text(yaml.dump(sections, Dumper=QuotingDumper, sort_keys=False), encoding='utf-8')
    return path


@dataclass
class NodeProcess:
    """One started node (or the composed process of several): its process and its log file."""

    name: str
    command: list[str]
    log_path: Path
    hosts: tuple[str, ...] = ()  # the nodes this process runs: (name,) unless given
    process: subprocess.Popen[bytes] | ForkedProcess | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)
    _interrupted: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        self.hosts = self.hosts or (self.name,)

    @property
    def label(self) -> str:
        """How messages name it: ``node NAME``, or the composed process with its nodes."""
        if self.hosts == (self.name,):
            return f'node {self.name}'
        return f'the {self.name} process (nodes {", ".join(self.hosts)})'

    @property
    def module(self) -> str | None:
        """The node module the command runs with this interpreter (``-m piezo_bench...``), if it does."""
        if self.command[:2] == [sys.executable, '-m'] and self.command[2].startswith('piezo_bench.nodes.'):
            return self.command[2]
        return None

    def start(self, env: dict[str, str], server: ForkServer | None = None) -> None:
        """Start the command, or fork its node module from ``server`` (the same process, sooner)."""
        if server is not None and self.module is not None:
            self.process = server.spawn(self.module, self.command[3:], self.log_path)
            return
        self._log = self.log_path.open('wb')
        self.process = subprocess.Popen(
            self.command, env=env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def exit_code(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def cpu_seconds(self) -> float | None:
        """User plus system CPU time the node has used so far (from /proc; ``None`` without it)."""
        if self.process is None:
            return None
        try:
            fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def log_tail(self, lines: int = 6) -> str:
        """What the node said of its end: its own ``NAME: error: ...`` line if it wrote one
        (a node that stops itself does, and rclpy then logs the exception's traceback after
        it), else the last ``lines`` lines of its log."""
        useful = [line for line in log_lines(self.log_path) or [] if 'RTPS_TRANSPORT_SHM' not in line]
        own_words = [line for line in useful if ': error: ' in line]
        return own_words[-1] if own_words else '\n'.join(useful[-lines:])

    def interrupt(self) -> None:
        """Send SIGINT once (the node shuts down cleanly)."""
        if self.process is not None and self.process.poll() is None and not self._interrupted:
            self._interrupted = True
            with contextlib.suppress(ProcessLookupError):
                self.process.send_signal(signal.SIGINT)

    def stop(self, grace_s: float = 10.0) -> int | None:
        """SIGINT (once), then SIGTERM, then SIGKILL: only this process, by its PID."""
        if self.process is None:
            return None
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.process.poll() is not None:
                break
            if sig == signal.SIGINT:
                self.interrupt()
            else:
                try:
                    self.process.send_signal(sig)
                except ProcessLookupError:
                    break
            try:
                self.process.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        if self._log is not None:
            self._log.close()
        code = self.process.poll()
        if isinstance(self.process, ForkedProcess) and code is not None:
            self.process.close()  # its pidfd
        return code
