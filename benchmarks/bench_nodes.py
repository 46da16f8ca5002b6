"""Speed of the node bench, with and without recording, beside the in-process engines.

Usage: python benchmarks/bench_nodes.py [--repeats 5] [--duration-s 60]

Every figure is measured in this one run on this machine, the median of ``--repeats``,
the cases interleaved so that the machine's noise falls on all alike: the run itself
(from the go signal to the final report, the real-time factor "once started"), the
start-up (processes, imports, discovery), the runner's whole run, and the whole
``piezo-bench run road --bag`` command as a user types it (interpreter start to exit).

The start-up floor: 6 (7) bare rclpy processes (import rclpy, create one node, exit) started
at once, against the bench's start-up of 6 nodes (6 and the recorder). The bench forks its
node processes from one interpreter that has imported their modules
(`piezo_bench.bench.forkserver`); two more cases start each node by its command instead
(``python -m piezo_bench.nodes.NAME``, as ``ros2 run`` does), for comparison.

A third case runs the plain bench beside an idle reader: one more process that subscribes
to the eight frame topics with the recorder's QoS and never takes a message. What it adds
is what any recorder costs the publishers before it does any work of its own.

The composed bench (``--engine composed``: the same nodes as components of one process)
runs plain and recorded too. Its start-up floor is one process that does what every bench
process must: import rclpy, create one node, exit, and load the kernels (import the module
that holds them and call each, `compile_kernels`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from piezo_bench.bench.runner import BenchRunner
from piezo_bench.bench.scenario import RunConfig
from piezo_bench.core import RoadParams, simulate_road, simulate_road_split


def _node_run(
    config: RunConfig,
    bag: Path | None,
    domain: int,
    cpu: dict[str, list[float]],
    *,
    composed: bool = False,
    fork: bool = True,
) -> tuple[float, ...]:
    """One run: (run, start-up, runner total) wall times; each process's CPU per frame into ``cpu``."""
    started = time.monotonic()
    outcome = BenchRunner(
        config.scenario,
        config.node_overrides(),
        bag=bag,
        domain_id=domain,
        total_frames=config.total_frames(),
        composed=composed,
        fork_nodes=fork,
    ).run()
    for warning in outcome.warnings:  # a node's teardown watchdog adds its 2 s to this run
        print(f'warning: {warning}', file=sys.stderr)
    for name, seconds in outcome.node_cpu_s.items():
        if seconds is not None:
            cpu.setdefault(name, []).append(1e3 * seconds / config.total_frames())
    return outcome.run_wall_s, outcome.startup_s, time.monotonic() - started


def _print_cpu_per_frame(cpu: dict[str, list[float]]) -> None:
    """Each node's CPU per frame while the run goes, with the recorder: less noisy than wall time."""
    medians = {name: statistics.median(v) for name, v in cpu.items()}
    print('\nCPU per 100-sample frame while running, with the recorder (ms, median of the recorded runs):')
    for name, ms in sorted(medians.items(), key=lambda kv: -kv[1]):
        print(f'  {name:<20} {ms:6.3f}')
    print(f'  {"all nodes":<20} {sum(medians.values()):6.3f}')


def _idle_reader_process(domain: int) -> None:
    """The idle reader itself (run as ``--idle-reader DOMAIN``): subscribe, never take."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray

    from piezo_bench.contract import FRAME_TOPICS
    from piezo_bench.frames import CREDIT_WINDOW_FRAMES
    from piezo_bench.nodes.qos import frame_qos

    os.environ['ROS_DOMAIN_ID'] = str(domain)
    stop: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, _: stop.append(signum))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('idle_reader')
    for topic in FRAME_TOPICS:  # no executor: the middleware receives, nothing takes
        node.create_subscription(Float64MultiArray, topic, lambda _: None, frame_qos(CREDIT_WINDOW_FRAMES), raw=True)
    while not stop:
        time.sleep(0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    rclpy.get_default_context().destroy()  # its shared memory goes with it


@contextlib.contextmanager
def _idle_reader(domain: int) -> Iterator[None]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    reader = subprocess.Popen([sys.executable, __file__, '--idle-reader', str(domain)], env=env)
    time.sleep(1.0)  # imported and announced before the bench's nodes start
    try:
        yield
    finally:
        reader.send_signal(signal.SIGINT)
        reader.wait(timeout=30)


_BARE_NODE = (
    'import rclpy, sys; rclpy.init(); node = rclpy.create_node(sys.argv[1]); node.destroy_node(); rclpy.try_shutdown()'
)


_BARE_NODE_AND_KERNELS = _BARE_NODE + '; from piezo_bench.core.stepping import compile_kernels; compile_kernels()'


def _bare_rclpy(n: int, domain: int, program: str = _BARE_NODE) -> float:
    """The start-up floor: ``n`` bare rclpy processes (import, one node, exit) started at once,
    with this interpreter and the bench's environment, until the last one has exited."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    started = time.monotonic()
    procs = [subprocess.Popen([sys.executable, '-c', program, f'bare_{k}'], env=env) for k in range(n)]
    codes = [proc.wait(timeout=60) for proc in procs]
    if any(codes):  # a process that failed early would make the floor look low
        msg = f'a bare rclpy process failed: exit codes {codes}'
        raise RuntimeError(msg)
    return time.monotonic() - started


def _cli_run(duration: float, bag: Path, domain: int) -> float:
    command = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run', 'road', '--duration-s', f'{duration:g}']
    command += ['--seed', '1', '--bag', str(bag), '--domain-id', str(domain)]
    started = time.monotonic()
    subprocess.run(command, check=True, capture_output=True)
    return time.monotonic() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--idle-reader', type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.idle_reader is not None:
        _idle_reader_process(args.idle_reader)
        return
    duration = args.duration_s
    config = RunConfig(scenario='road', road_class='C', seed=1, duration_s=duration)
    work = Path(tempfile.mkdtemp(prefix='piezo_bench_bench_'))
    rows = []
    cases = (
        ('plain', 'node bench, 6 nodes'),
        ('idle', 'node bench, 6 nodes + an idle reader'),
        ('recorded', 'node bench, 6 nodes + recorder'),
        ('composed', 'composed bench, 6 nodes'),
        ('composed_recorded', 'composed bench, 6 nodes + recorder'),
        ('exec', 'node bench, 6 nodes, each by its command'),
        ('exec_recorded', 'node bench, 6 + recorder, by commands'),
    )
    runs: dict[str, list[tuple[float, ...]]] = {key: [] for key, _ in cases}
    cpu: dict[str, dict[str, list[float]]] = {key: {} for key, _ in cases}
    commands = []
    floors: dict[int, list[float]] = {6: [], 7: []}
    composed_floor: list[float] = []
    for i in range(args.repeats):  # interleaved: every case, the CLI command, the floors
        for n in floors:
            floors[n].append(_bare_rclpy(n, 119))
        composed_floor.append(_bare_rclpy(1, 119, _BARE_NODE_AND_KERNELS))
        for j, (key, _) in enumerate(cases):
            domain = 120 + (10 * i + j) % 110  # ROS domain ids go up to 232
            bag = work / f'bag_{key}_{i}' if key.endswith('recorded') else None
            kind = {'composed': key.startswith('composed'), 'fork': not key.startswith('exec')}
            with _idle_reader(domain) if key == 'idle' else contextlib.nullcontext():
                runs[key].append(_node_run(config, bag, domain, cpu[key], **kind))
        commands.append(_cli_run(duration, work / f'cli_{i}', 120 + (10 * i + 9) % 110))
    for key, label in cases:
        run_wall, startup, total = (statistics.median(x) for x in zip(*runs[key], strict=True))
        rows.append((label, run_wall, startup, total))
    for label, fn in (
        ('in-process engine, tight', lambda: simulate_road(RoadParams(seed=1), duration)),
        ('in-process engine, split like the nodes', lambda: simulate_road_split(RoadParams(seed=1), duration)),
    ):
        fn()
        walls = []
        for _ in range(max(3, args.repeats)):
            t = time.perf_counter()
            fn()
            walls.append(time.perf_counter() - t)
        rows.append((label, statistics.median(walls), 0.0, statistics.median(walls)))
    print(f'{duration:.0f} s class C road, 1 kHz, 100-sample frames; median of {args.repeats}')
    print(f'{"case":<42} {"run (s)":>8} {"x real time":>12} {"start-up (s)":>13} {"runner (s)":>11}')
    for label, run_wall, startup, total in rows:
        print(f'{label:<42} {run_wall:>8.2f} {duration / run_wall:>12.0f} {startup:>13.2f} {total:>11.2f}')
    for key, label in cases:
        each = ', '.join(f'{t:.2f}' for _, _, t in runs[key])
        print(f'runner total, each repeat, {label}: {each}')
    plain, idle, recorded = rows[0][1], rows[1][1], rows[2][1]
    floor6, floor7 = (statistics.median(floors[n]) for n in (6, 7))
    print(f'\nstart-up floor: 6 bare rclpy processes started at once {floor6:.2f} s, 7 of them {floor7:.2f} s')
    print(
        f"  the bench's start-up against it: 6 nodes {rows[0][2] / floor6:.2f}x, "
        f'6 + recorder {rows[2][2] / floor7:.2f}x (target <= 1.2)'
    )
    print(
        f'  each node started by its command instead: 6 nodes {rows[5][2] / floor6:.2f}x, '
        f'6 + recorder {rows[6][2] / floor7:.2f}x'
    )
    floor1 = statistics.median(composed_floor)
    print(f'composed start-up floor: one bare rclpy process that loads the kernels {floor1:.2f} s')
    print(
        f"  the composed bench's start-up against it: 6 nodes {rows[3][2] / floor1:.2f}x, "
        f'6 + recorder {rows[4][2] / floor1:.2f}x (target <= 2)'
    )
    print(f'\nrecording adds {100 * (recorded / plain - 1):.0f} % to the run')
    print(f'an idle reader (subscribes to the frame topics, takes nothing) adds {100 * (idle / plain - 1):.0f} %')
    spread = f'{min(commands):.2f}-{max(commands):.2f}'
    print(f'whole command `piezo-bench run road --bag`: {statistics.median(commands):.2f} s (range {spread})')
    recorded_rtf = sorted(duration / r[0] for r in runs['recorded'])
    print(f'x real time with the recorder, each repeat: {", ".join(f"{x:.0f}" for x in recorded_rtf)}')
    if all(cpu.values()):  # where /proc tells
        print('\nCPU per 100-sample frame of the bench nodes (ms, median of the runs):')
        for key, label in cases:
            print(f'  {label:<40} {sum(statistics.median(v) for v in cpu[key].values()):6.3f}')
        _print_cpu_per_frame(cpu['recorded'])
    shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
