"""What the live view costs: recorded runs with ``--live`` and one connected client, beside runs without.

Usage: python benchmarks/bench_live.py [--repeats 5] [--duration-s 60]

Each repeat runs the recorded 60 s class C road twice, in turn (so the machine's drift falls
on both alike): once plain, once with the live view (the recorder serves it) and a foxglove.sdk.v1
WebSocket client that subscribes every channel and reads everything. The client is a
process of its own, as a viewer is (in this process it would take the GIL from the runner
that watches the run). Prints the median run time (go signal to report) of each, their
ratio, and the messages the client got; and the CPU each run took, the nodes', this
process's (the runner's) and the client's: steadier than wall time on a machine whose speed
moves between runs.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from piezo_bench.bench.runner import BenchRunner
from piezo_bench.bench.scenario import RunConfig


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _client(port: int) -> None:
    """The client process (``--client PORT``): connect (retrying while the bench starts),
    subscribe everything, read until the server closes; print the messages read and the CPU
    it took from its connection on."""
    import websockets

    async def main() -> None:
        for _ in range(600):
            try:
                ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'])
                break
            except OSError:
                await asyncio.sleep(0.05)
        else:
            print(json.dumps({'received': 0, 'cpu_s': _own_cpu()}))
            return
        received = 0
        connected = _own_cpu()  # its interpreter's start and imports are not the view's cost
        try:
            async for data in ws:
                if isinstance(data, str):
                    message = json.loads(data)
                    if message['op'] == 'advertise':
                        subscriptions = [{'id': c['id'], 'channelId': c['id']} for c in message['channels']]
                        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))
                elif data[0] == 1:
                    received += 1
        except websockets.ConnectionClosed:
            pass
        print(json.dumps({'received': received, 'cpu_s': _own_cpu() - connected}))

    asyncio.run(main())


def _own_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _run(config: RunConfig, live: bool, domain: int, counts: list[int]) -> tuple[float, dict[str, float]]:
    """(run wall time, CPU by whom: the recorder, the other nodes, the runner, the client) [s]."""
    bag = Path(tempfile.mkdtemp(prefix='bench_live_')) / 'bag'
    port = _free_port()
    client = None
    if live:
        command = [sys.executable, __file__, '--client', str(port)]
        client = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    before = resource.getrusage(resource.RUSAGE_SELF)
    outcome = BenchRunner(
        config.scenario,
        config.node_overrides(),
        bag=bag,
        domain_id=domain,
        total_frames=config.total_frames(),
        live={'port': port} if live else None,
    ).run()
    after = resource.getrusage(resource.RUSAGE_SELF)
    nodes = {name: cpu or 0.0 for name, cpu in outcome.node_cpu_s.items()}
    used = {
        'recorder': nodes.pop('recorder'),
        'other nodes': sum(nodes.values()),
        'runner': after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime,
        'client': 0.0,
    }
    if client is not None:
        out, _ = client.communicate(timeout=30.0)
        read = json.loads(out)
        counts.append(read['received'])
        used['client'] = read['cpu_s']
    return outcome.run_wall_s, used


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--client', type=int, metavar='PORT', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.client is not None:
        _client(args.client)
        return
    config = RunConfig(scenario='road', duration_s=args.duration_s)
    plain: list[float] = []
    live: list[float] = []
    cpu: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    counts: list[int] = []
    for k in range(args.repeats):
        for with_live, walls in ((False, plain), (True, live)):
            wall, used = _run(config, with_live, 40 + 2 * with_live + k % 2, counts)
            walls.append(wall)
            cpu[with_live].append(used)
    p, q = statistics.median(plain), statistics.median(live)
    print(f'{args.duration_s:g} s class C road with the recorder, median of {args.repeats}, interleaved')
    for label, runs, median in (('plain', plain, p), ('--live + 1 client', live, q)):
        spread = ', '.join(f'{x:.2f}' for x in runs)
        print(f'  {label:<26} {median:.3f} s ({args.duration_s / median:.0f}x)  runs {spread}')
    print(f'  the live view adds {100 * (q / p - 1):.0f} % to the run (target: at most 15 %)')
    total = {k: statistics.median(sum(run.values()) for run in runs) for k, runs in cpu.items()}
    print(f'  CPU per run (s, medians): {total[False]:.2f} plain, {total[True]:.2f} with the view and client', end='')
    print(f' (+{100 * (total[True] / total[False] - 1):.0f} %), of which')
    for part in cpu[False][0]:
        plain_part, live_part = (statistics.median(run[part] for run in cpu[k]) for k in (False, True))
        print(f'    {part:<12} {plain_part:5.2f} plain, {live_part:5.2f} with the view')
    print(f'  messages the client got per run: {", ".join(str(c) for c in counts)}')


if __name__ == '__main__':
    main()
