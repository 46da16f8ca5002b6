"""Node processes forked from one preloaded interpreter: separate processes without each one's start-up.

A node process started as ``python -m piezo_bench.nodes.NAME`` spends most of its start-up
before its node exists: the interpreter, the wheels' bootstrapper that re-executes it, and
the imports of rclpy, numpy and the package (~0.3 s of CPU each, six or seven at once on the
machine's cores). The runner instead starts this server once: it imports the node modules of
the run, then forks one child per node; a child is the same process the command would make
(its own PID, log file, signals, DDS participant), in the state its imports leave, and runs
the node module's ``main()`` with the command's arguments.

The server forks before anything of ROS is initialised and starts no threads of its own:
each child has one thread (the libraries' idle ones, LTTng-UST's listeners waiting for a
session daemon and OpenBLAS's pool, which has a fork handler, stay behind). It ignores the
signals a terminal or a job control sends the whole group (SIGINT, SIGTERM, SIGHUP: they
are for the runner and the nodes, and the runner ends the server); a child gets back the
dispositions the server inherited, as a node started by its command would. It reports each
child's exit status and ends when its input closes and its children have ended. The runner
holds a pidfd of each child, so that its signals reach that process and no other even after
the server has reaped it, and it ends a run whose server has died. `ros2 run` and the launch
files still start each node by its executable.

Protocol (one JSON object per line): the runner writes ``{"id", "module", "argv", "log"}``;
the server answers ``{"id", "pid"}`` for each, and ``{"exited": pid, "code": code}`` when a
child ends (``code`` as `subprocess.Popen.returncode`: negative for a signal). A spawn that
gives up waiting writes ``{"cancel": id}``: the server kills that child if it has forked it
(it is the one that reaps it, so the PID is still that child's).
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
import time
import traceback
from pathlib import Path
from typing import IO, Any

from .logs import log_lines

__all__ = ['SPAWN_TIMEOUT_S', 'UNKNOWN_STATUS', 'ForkServer', 'ForkedProcess', 'main']

#: The exit status of a child that ended after its server: the status was not seen.
UNKNOWN_STATUS = 255
#: How long a spawn waits for the server's answer [s]: a fork takes milliseconds, a machine
#: that stalls the server this long is not going to run a bench.
SPAWN_TIMEOUT_S = 60.0

#: The signals the server ignores and its children get back as the server found them.
_GROUP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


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
        self._next_id = 0
        self._answers: dict[int, int] = {}  # request id -> PID
        self._abandoned: set[int] = set()  # requests whose spawn gave up waiting
        self._codes: dict[int, int] = {}
        self._ended = False
        self._children: list[ForkedProcess] = []
        self._reader = threading.Thread(target=self._read, name='forkserver-reader', daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        try:
            for line in self.process.stdout:
                try:
                    message = json.loads(line)
                except ValueError:
                    continue  # not the protocol's (a module that printed while imported)
                if not isinstance(message, dict) or not ({'pid', 'exited'} & message.keys()):
                    continue
                with self._changed:
                    if 'pid' in message:
                        request, pid = int(message['id']), int(message['pid'])
                        if request in self._abandoned:  # cancelled: the server kills it
                            self._abandoned.discard(request)
                        else:
                            self._answers[request] = pid
                    else:
                        self._codes[int(message['exited'])] = int(message['code'])
                    self._changed.notify_all()
        finally:
            with self._changed:  # the server ended: no more answers
                self._ended = True
                self._changed.notify_all()

    @property
    def ended(self) -> bool:
        """The server has ended and every status it sent has been read."""
        with self._lock:
            return self._ended

    def spawn(self, module: str, argv: list[str], log_path: Path, timeout_s: float = SPAWN_TIMEOUT_S) -> ForkedProcess:
        """Fork a child that runs ``module``'s ``main()`` with ``sys.argv = [its file, *argv]``;
        `OSError` if the server has ended or does not answer within ``timeout_s``."""
        with self._changed:
            request = self._next_id
            self._next_id += 1
            line = json.dumps({'id': request, 'module': module, 'argv': argv, 'log': str(log_path)}) + '\n'
            try:
                assert self.process.stdin is not None
                self.process.stdin.write(line.encode())
                self.process.stdin.flush()
                sent = True
            except BrokenPipeError:  # its input is closed: it has ended, or is ending
                sent = False
            if sent:
                self._changed.wait_for(lambda: request in self._answers or self._ended, timeout=timeout_s)
            pid = self._answers.pop(request, -1)
            ended = self._ended or not sent
            if pid < 0 and not ended:  # it may still fork it: it must not run
                self._abandoned.add(request)
                with contextlib.suppress(BrokenPipeError, OSError):
                    self.process.stdin.write((json.dumps({'cancel': request}) + '\n').encode())
                    self.process.stdin.flush()
        if pid < 0:
            if ended:
                msg = f'the node fork server ended before it started {module}: {_tail(self.log_path)}'
            else:
                msg = f'the node fork server did not start {module} within {timeout_s:g} s: {_tail(self.log_path)}'
            raise OSError(msg)
        try:
            handle = os.pidfd_open(pid)  # this process, whatever becomes of its PID
        except ProcessLookupError:  # already ended (and reaped by the server)
            handle = -1
        child = ForkedProcess(pid, self, handle)
        self._children.append(child)
        return child

    def exit_code(self, pid: int) -> int | None:
        with self._lock:
            return self._codes.get(pid)

    def wait_exit(self, pid: int, timeout: float | None) -> int | None:
        with self._changed:
            self._changed.wait_for(lambda: pid in self._codes or self._ended, timeout=timeout)
            return self._codes.get(pid)

    def close(self, timeout_s: float = 15.0) -> None:
        """Close its input: it ends once its children have. The runner has stopped them; any
        still running get SIGINT from the server, then SIGKILL (see `main`), and here SIGKILL
        if the server itself is gone, so that no node outlives its run."""
        with contextlib.suppress(BrokenPipeError, OSError):
            assert self.process.stdin is not None
            self.process.stdin.close()
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout=5.0)
        for child in self._children:
            if child.poll() is None:
                child.kill()
            child.close()
        self._log.close()


class ForkedProcess:
    """A child of the fork server, with what the runner uses of `subprocess.Popen`: its exit
    status comes from the server; its signals go through its pidfd (``handle``)."""

    def __init__(self, pid: int, server: ForkServer, handle: int) -> None:
        self.pid = pid
        self._server = server
        self._handle = handle

    def poll(self) -> int | None:
        code = self._server.exit_code(self.pid)
        if code is None and self._server.ended and not self._running():
            return UNKNOWN_STATUS  # ended after the server did: nobody saw its status
        return code

    def _running(self) -> bool:
        if self._handle < 0:
            return False
        readable, _, _ = select.select([self._handle], [], [], 0)
        return not readable  # a pidfd turns readable when its process ends

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def wait(self, timeout: float | None = None) -> int:
        code = self._server.wait_exit(self.pid, timeout)
        if code is None and self._server.ended and self._handle >= 0:  # wait for the process itself
            select.select([self._handle], [], [], timeout)
        code = self.poll()
        if code is None:
            raise subprocess.TimeoutExpired(f'pid {self.pid}', timeout or 0.0)
        return code

    def send_signal(self, sig: int) -> None:
        """Signal this process, never another that took its PID (`ProcessLookupError` once ended)."""
        if self._handle < 0:
            raise ProcessLookupError(self.pid)
        signal.pidfd_send_signal(self._handle, sig)

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.send_signal(signal.SIGKILL)

    def close(self) -> None:
        """Let go of its pidfd (once it has ended)."""
        if self._handle >= 0:
            os.close(self._handle)
            self._handle = -1


def _tail(path: Path, lines: int = 3) -> str:
    text = log_lines(path)
    if text is None:
        return 'no log'
    return ' | '.join(text[-lines:]) or 'its log is empty'


# --- the server process --------------------------------------------------------------------


def _child(module: str, argv: list[str], log: str, inherited: dict[int, Any]) -> None:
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
        for sig, disposition in inherited.items():  # as the command's process would have them
            signal.signal(sig, disposition)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.set_wakeup_fd(-1)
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


#: How long children the runner did not stop get after SIGINT before SIGKILL [s].
_ORPHAN_GRACE_S = 10.0


def _stop_orphans(children: set[int], closed_at: float | None) -> float:
    """The runner has gone (or ended without stopping them): SIGINT its remaining children
    at once (they close their bags), SIGKILL them after `_ORPHAN_GRACE_S`. They are the
    server's unreaped children, so their PIDs are theirs."""
    now = time.monotonic()
    if closed_at is None or now - closed_at >= _ORPHAN_GRACE_S:
        sig = signal.SIGINT if closed_at is None else signal.SIGKILL
        for pid in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
    return now if closed_at is None else closed_at


def _send(out: IO[bytes], message: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):  # the runner has gone: the orphans are still stopped
        out.write((json.dumps(message) + '\n').encode())
        out.flush()


def main() -> int:
    """The server (``python -m piezo_bench.bench.forkserver MODULE...``): import the modules,
    then fork a child per request until its input closes and its children have ended."""
    # a group's Ctrl-C, SIGTERM or hang-up is for the runner and the nodes; python -m gave
    # SIGINT its KeyboardInterrupt handler unless it was ignored: a child gets that back
    inherited = {sig: signal.getsignal(sig) for sig in _GROUP_SIGNALS}
    for sig in _GROUP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    for module in sys.argv[1:]:
        importlib.import_module(module)
    # a child's end wakes the loop (SIGCHLD through the wakeup pipe), as does a request
    wake_read, wake_write = os.pipe()
    os.set_blocking(wake_write, False)
    signal.set_wakeup_fd(wake_write)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    out = sys.stdout.buffer
    buffered = b''
    open_input = True
    children: set[int] = set()
    requests: dict[int, int] = {}  # request id -> PID of its unreaped child
    closed_at: float | None = None  # when the input closed with children still running
    while open_input or children:
        if not open_input and children:
            closed_at = _stop_orphans(children, closed_at)
        readable, _, _ = select.select([0, wake_read] if open_input else [wake_read], [], [], 1.0)
        if wake_read in readable:
            os.read(wake_read, 4096)
        if 0 in readable:
            chunk = os.read(0, 65536)
            open_input = bool(chunk)
            buffered += chunk
            *lines, buffered = buffered.split(b'\n')
            for line in lines:
                request = json.loads(line)
                if 'cancel' in request:  # a spawn that gave up waiting: its child must not run
                    cancelled = requests.get(int(request['cancel']))
                    if cancelled is not None:
                        os.kill(cancelled, signal.SIGKILL)  # unreaped: still that child
                    continue
                sys.stdout.flush()
                sys.stderr.flush()
                pid = os.fork()
                if pid == 0:
                    os.close(wake_read)
                    os.close(wake_write)
                    _child(request['module'], request['argv'], request['log'], inherited)
                children.add(pid)
                requests[int(request['id'])] = pid
                _send(out, {'id': request['id'], 'pid': pid})
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            children.discard(pid)
            requests = {k: v for k, v in requests.items() if v != pid}
            _send(out, {'exited': pid, 'code': os.waitstatus_to_exitcode(status)})
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
