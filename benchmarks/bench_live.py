"""What the live view costs: recorded runs with ``--live`` and one connected client, beside runs without.

Usage: python benchmarks/bench_live.py [--repeats 5] [--duration-s 60]

Each repeat runs the recorded 60 s class C road twice, in turn (so the machine's drift falls
on both alike): once plain, once with the live_view node and a foxglove.sdk.v1 WebSocket
client in this process that subscribes every channel and reads everything. Prints the
median run time (go signal to report) of each, their ratio, and the messages the client got;
and the CPU each run took, the nodes' and this process's (the runner's and the client's):
steadier than wall time on a machine whose speed moves between runs.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import socket
import statistics
import tempfile
import threading
from pathlib import Path

from piezo_bench.bench.runner import BenchRunner
from piezo_bench.bench.scenario import RunConfig


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _client(port: int, counts: list[int]) -> None:
    """Connect (retrying while the bench starts), subscribe everything, read until the server closes."""
    import websockets

    async def main() -> None:
        for _ in range(600):
            try:
                ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'])
                break
            except OSError:
                await asyncio.sleep(0.05)
        else:
            return
        received = 0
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
        counts.append(received)

    asyncio.run(main())


def _run(config: RunConfig, live: bool, domain: int, counts: list[int]) -> tuple[float, float]:
    """(run wall time, CPU of the nodes and of this process during the run) [s]."""
    bag = Path(tempfile.mkdtemp(prefix='bench_live_')) / 'bag'
    port = _free_port()
    client = None
    if live:
        client = threading.Thread(target=_client, args=(port, counts), daemon=True)
        client.start()
    before = resource.getrusage(resource.RUSAGE_SELF)
    outcome = BenchRunner(
        config.scenario,
        config.node_overrides(),
        bag=bag,
        domain_id=domain,
        total_frames=config.total_frames(),
        live={'port': port} if live else None,
    ).run()
    if client is not None:
        client.join(30.0)
    after = resource.getrusage(resource.RUSAGE_SELF)
    own = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return outcome.run_wall_s, sum(cpu or 0.0 for cpu in outcome.node_cpu_s.values()) + own


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--duration-s', type=float, default=60.0)
    args = parser.parse_args()
    config = RunConfig(scenario='road', duration_s=args.duration_s)
    plain: list[float] = []
    live: list[float] = []
    cpu: dict[bool, list[float]] = {False: [], True: []}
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
    cpu_plain, cpu_live = statistics.median(cpu[False]), statistics.median(cpu[True])
    print(f'  CPU per run, nodes and this process: {cpu_plain:.2f} s plain, {cpu_live:.2f} s with the view and client')
    print(f'    (+{100 * (cpu_live / cpu_plain - 1):.0f} %)')
    print(f'  messages the client got per run: {", ".join(str(c) for c in counts)}')


if __name__ == '__main__':
    main()
