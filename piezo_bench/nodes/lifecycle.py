"""`run_node`, the ``main()`` of every bench node: init, build, spin, shut down, exit.

SIGINT and SIGTERM ask for a clean stop (the recorder closes its bag); the DDS teardown
that follows is bounded by a watchdog (below). Two node parameters, declared by
`BenchNode`, change how a node ends, both off by default and both set explicitly:

- ``fast_exit`` (the runner sets it): once everything is closed, skip the interpreter's
  finalization, ~0.2 s of CPU per node at shutdown;
- ``profile_dir`` (developers): write a cProfile of the node's run, from its construction
  to its close (before the DDS teardown), to ``DIR/NAME.prof`` (a process of several nodes,
  the composed bench: ``DIR/composed.prof``).

A node whose ``close()`` fails is named on stderr (``NAME: error: close failed: ...``) and the
process exits with status 1, after every other node has closed and the teardown is done.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from .bench_node import BenchNode
from .parameters import NodeStartupError

__all__ = ['TEARDOWN_TIMEOUT_S', 'run_node', 'run_nodes']

#: Longest the DDS teardown may take before the watchdog ends the process (SIGALRM, exit -14);
#: a normal one takes 0.1-0.2 s, all nodes at once on two cores.
TEARDOWN_TIMEOUT_S = 2


def run_node(factory: Callable[..., BenchNode], argv: list[str] | None = None) -> int:
    """main() of a bench node: init, build, spin, and shut down cleanly on SIGINT or SIGTERM."""
    return run_nodes([('', factory)], argv)


def run_nodes(factories: Sequence[tuple[str, Callable[..., BenchNode]]], argv: list[str] | None = None) -> int:
    """Host the nodes ``factories`` build, in this order, on one executor; shut them all down
    cleanly on SIGINT or SIGTERM, in the same order. Each factory comes with its node's name
    for a start-up error ('' for the executable's own name). One node is `run_node`; several
    are the composed bench (`piezo_bench.nodes.composed`).

    The executor is spun in ``spin_once`` steps so that the signal handlers run (the
    EventsExecutor's ``spin()`` stays in C++ and never sees a signal).
    """
    args = sys.argv if argv is None else argv
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signum)

    # kept until the process exits: a second signal during shutdown must not kill a
    # recorder that is closing its bag
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    nodes: list[BenchNode] = []
    code = 0
    profiler = None
    profile_path = ''
    fast_exit = False
    executor: Any = None
    building = ''
    try:
        for name, factory in factories:
            building = name or _executable_name(args)
            nodes.append(factory())
        fast_exit = all(node.fast_exit for node in nodes)
        profile_dir = next((node.profile_dir for node in nodes if node.profile_dir), '')
        if profile_dir:
            import cProfile

            own = nodes[0].get_name() if len(nodes) == 1 else 'composed'
            profile_path = os.path.join(profile_dir, f'{own}.prof')
            profiler = cProfile.Profile()
            profiler.enable()
        executor = _executor()
        for node in nodes:
            executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except NodeStartupError as exc:
        print(f'{building}: error: {exc}', file=sys.stderr, flush=True)
        code = 2
    except SystemExit as exc:
        code = int(exc.code) if isinstance(exc.code, int) else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:  # every node closes what it writes, whatever another one's close did
            try:
                node.close()
            except Exception as exc:  # named, and the process fails; the teardown goes on
                print(
                    f'{node.get_name()}: error: close failed: {type(exc).__name__}: {exc}', file=sys.stderr, flush=True
                )
                code = code or 1
            code = code or node.exit_code
        if profiler is not None:  # before the DDS teardown, which its watchdog may end
            profiler.disable()
            profiler.dump_stats(profile_path)
            profiler = None
        if nodes:
            _arm_teardown_watchdog()
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        executor = None
        rclpy.get_default_context().destroy()  # the DDS participant and its shared memory go now
        _disarm_teardown_watchdog()
    if fast_exit:
        # everything is closed (the recorder's bag included): skip the interpreter's finalization
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _executable_name(args: list[str]) -> str:
    return os.path.splitext(os.path.basename(args[0]))[0] if args else 'node'


def _arm_teardown_watchdog() -> None:
    """Bound the DDS teardown, which runs after everything of value is closed (the bag too).

    Destroying the node while its peers leave too can deadlock inside rclpy / rmw_fastrtps:
    seen here three times in some 400 runs, stuck in ``Node.destroy_node`` (the rcl node's
    finalisation) or in the destruction of a subscription (compare rclpy#1722 and
    rmw_fastrtps#646). Both watchdogs need no Python thread and no GIL: faulthandler's C
    thread writes every thread's stack to the log first, then the kernel's default SIGALRM
    action ends the process, which the runner recognises.
    """
    faulthandler.dump_traceback_later(0.75 * TEARDOWN_TIMEOUT_S, exit=False, file=sys.stderr)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(TEARDOWN_TIMEOUT_S)


def _disarm_teardown_watchdog() -> None:
    signal.alarm(0)
    faulthandler.cancel_dump_traceback_later()


def _executor() -> Any:
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
