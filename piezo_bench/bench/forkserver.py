"""Node processes forked from one preloaded interpreter: separate processes without each one's start-up.

A node process started as ``python -m piezo_bench.nodes.NAME`` spends most of its start-up
before its node exists: the interpreter, the wheels' bootstrapper that re-executes it, and
the imports of rclpy, numpy and the package (~0.3 s of CPU each, six or seven at once on the
machine's cores). The runner instead starts this server once: it imports the node modules of
the run, then forks one child per node; a child is the same process the command would make
(its own PID, log file, signals, DDS participant), in the state its imports leave, and runs
the node module's ``main()`` with the command's arguments.

The server forks before anything of ROS is initialised and holds no threads of its own, so
each child starts from a plain single-threaded interpreter. It ignores the terminal's Ctrl-C
(that is for the runner and the nodes, as for nodes started by their commands), reports each
child's exit status, and ends when its input closes and its children have ended. `ros2 run`
and the launch files still start each node by its executable.

Protocol (one JSON object per line): the runner writes ``{"module", "argv", "log"}``; the
server answers ``{"pid"}`` for each, and ``{"exited": pid, "code": code}`` when a child ends
(``code`` as `subprocess.Popen.returncode`: negative for a signal).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import traceback
from pathlib import Path
from typing import IO, Any

__all__ = ['ForkServer', 'ForkedProcess', 'main']

#: How long the server sleeps between looks at its input and its children [s].
_POLL_S = 0.01


class ForkServer:
    """The runner's side: one server process, and the node processes forked from it."""

    def __init__(self, modules: list[str], env: dict[str, str], log_path: Path) -> None:
        self._log = log_path.open('wb')
        self.process = subprocess.Popen(
            [sys.executable, '-m', __name__, *modules],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
        )
        self.log_path = log_path
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._pids: list[int] = []
        self._codes: dict[int, int] = {}
        self._reader = threading.Thread(target=self._read, name='forkserver-reader', daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            message = json.loads(line)
            with self._changed:
                if 'pid' in message:
                    self._pids.append(int(message['pid']))
                else:
                    self._codes[int(message['exited'])] = int(message['code'])
                self._changed.notify_all()
        with self._changed:  # the server ended: no more answers
            self._pids.append(-1)
            self._changed.notify_all()

    def spawn(self, module: str, argv: list[str], log_path: Path) -> ForkedProcess:
        """Fork a child that runs ``module``'s ``main()`` with ``sys.argv = [module, *argv]``."""
        request = json.dumps({'module': module, 'argv': argv, 'log': str(log_path)}) + '\n'
        with self._changed:
            try:
                assert self.process.stdin is not None
                self.process.stdin.write(request.encode())
                self.process.stdin.flush()
            except BrokenPipeError:
                self._pids.append(-1)
            if not self._changed.wait_for(lambda: bool(self._pids), timeout=60.0):
                self._pids.append(-1)
            pid = self._pids.pop(0)
        if pid < 0:
            msg = f'the node fork server ended before it started {module}: {_tail(self.log_path)}'
            raise OSError(msg)
        return ForkedProcess(pid, self)

    def exit_code(self, pid: int) -> int | None:
        with self._lock:
            return self._codes.get(pid)

    def wait_exit(self, pid: int, timeout: float | None) -> int | None:
        with self._changed:
            self._changed.wait_for(lambda: pid in self._codes or self.process.poll() is not None, timeout=timeout)
            return self._codes.get(pid)

    def close(self, timeout_s: float = 10.0) -> None:
        """Close its input: it ends once its children have (they are stopped by the runner)."""
        with contextlib.suppress(BrokenPipeError, OSError):
            assert self.process.stdin is not None
            self.process.stdin.close()
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout=5.0)
        self._log.close()


class ForkedProcess:
    """A child of the fork server, with what the runner uses of `subprocess.Popen`."""

    def __init__(self, pid: int, server: ForkServer) -> None:
        self.pid = pid
        self._server = server

    def poll(self) -> int | None:
        return self._server.exit_code(self.pid)

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def wait(self, timeout: float | None = None) -> int:
        code = self._server.wait_exit(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(f'pid {self.pid}', timeout or 0.0)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:  # an ended child's PID may be another process's by now
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return 'no log'
    return ' | '.join(text[-lines:]) or 'its log is empty'


# --- the server process --------------------------------------------------------------------


def _child(module: str, argv: list[str], log: str) -> None:
    """In the forked child: the node module's ``main()`` as its command would run it; never returns."""
    code: Any = 1
    try:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        node_module = importlib.import_module(module)
        sys.argv = [str(node_module.__file__), *argv]  # what ``python -m MODULE ARGV...`` makes
        code = node_module.main()
    except SystemExit as exc:
        code = exc.code
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        if code is None:
            code = 0
        elif not isinstance(code, int):
            print(code, file=sys.stderr)
            code = 1
        os._exit(code)


def _send(out: IO[bytes], message: dict[str, Any]) -> None:
    out.write((json.dumps(message) + '\n').encode())
    out.flush()


def main() -> int:
    """The server (``python -m piezo_bench.bench.forkserver MODULE...``): import the modules,
    then fork a child per request until its input closes and its children have ended."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the runner and the nodes
    for module in sys.argv[1:]:
        importlib.import_module(module)
    out = sys.stdout.buffer
    buffered = b''
    open_input = True
    children: set[int] = set()
    while open_input or children:
        readable, _, _ = select.select([0] if open_input else [], [], [], _POLL_S)
        if readable:
            chunk = os.read(0, 65536)
            open_input = bool(chunk)
            buffered += chunk
            *lines, buffered = buffered.split(b'\n')
            for line in lines:
                request = json.loads(line)
                sys.stdout.flush()
                sys.stderr.flush()
                pid = os.fork()
                if pid == 0:
                    _child(request['module'], request['argv'], request['log'])
                children.add(pid)
                _send(out, {'pid': pid})
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            children.discard(pid)
            _send(out, {'exited': pid, 'code': os.waitstatus_to_exitcode(status)})
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
