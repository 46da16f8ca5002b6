"""What one frame message costs on this machine, and why it depends on how often they come.

Usage: python benchmarks/bench_message_cost.py [--messages 1500] [--domain-id 99]

The node bench's speed is set by the CPU each process spends per frame message, not by the
models (the in-process engine is 10-20x faster). This script measures that cost outside the
bench, so that a slow bench run can be told apart from a slow machine:

1. the same small piece of Python (encoding and decoding one 3-channel frame, as every
   node does per message) timed hot and after the thread has slept a while: on a shared
   virtual machine the caches are cold after a sleep, and every node sleeps between frames;
2. one publisher and one subscriber process exchanging raw 100-sample frames with the
   bench's QoS, paced at several rates: the CPU per message on each side, from getrusage.
   The subscriber is a bench node (`BenchNode`), once event-driven (woken per message)
   and once polled (taking whatever has come every ``poll_period_s``, 10 ms), as the
   bench's nodes off the mechanical loop are.

Each process is shut down cleanly, so that Fast DDS removes its shared-memory files.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from piezo_bench.frames import CREDIT_WINDOW_FRAMES, Frame, decode_cdr, encode_cdr

RATES_PER_S = (10000.0, 3000.0, 500.0)
SLEEPS_S = (0.0, 5e-5, 6.7e-4, 3.3e-3)


def _frame() -> Frame:
    rng = np.random.default_rng(1)
    return Frame.of(7, 0.7, 1e-3, force_N=rng.normal(size=100), displacement_m=rng.normal(size=100), v=np.ones(100))


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def cold_cache_cost(repeats: int = 2000) -> None:
    frame = _frame()
    print('1. encode + decode of one frame (us of thread CPU, median of', repeats, 'calls)')
    for sleep_s in SLEEPS_S:
        times = []
        for _ in range(repeats):
            if sleep_s:
                time.sleep(sleep_s)
            started = time.thread_time()
            decode_cdr(encode_cdr(frame))
            times.append(time.thread_time() - started)
        label = 'hot (no sleep between calls)' if not sleep_s else f'after sleeping {sleep_s * 1e3:.2f} ms'
        print(f'   {label:<32} {1e6 * float(np.median(times)):7.1f}')


def _role(role: str, messages: int, rate: float) -> None:
    """One side of the exchange, in its own process; prints its CPU per message."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64MultiArray

    from piezo_bench.nodes.bench_node import BenchNode
    from piezo_bench.nodes.qos import frame_qos

    rclpy.init()
    qos = frame_qos(CREDIT_WINDOW_FRAMES)  # the bench's QoS
    if role == 'pub':
        node = rclpy.create_node('message_cost_pub')
    else:
        received = [0]
        first_cpu: list[float] = []

        def on_frame(_: Frame) -> None:
            if not first_cpu:
                first_cpu.append(_cpu_s())
            received[0] += 1

        node = BenchNode('message_cost_sub')
        node.subscribe_frames('/message_cost', on_frame, polled=role == 'polled')
    executor = EventsExecutor()
    executor.add_node(node)
    if role == 'pub':
        publisher = node.create_publisher(Float64MultiArray, '/message_cost', qos)
        raw = encode_cdr(_frame())
        while publisher.get_subscription_count() < 1:
            executor.spin_once(timeout_sec=0.01)
        time.sleep(0.5)  # let the reader settle
        started_cpu, started = _cpu_s(), time.monotonic()
        for i in range(messages):
            publisher.publish(raw)
            delay = started + (i + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        print(f'{1e6 * (_cpu_s() - started_cpu) / messages:.1f}', flush=True)
        time.sleep(0.5)  # the subscriber takes the last ones
    else:
        deadline = time.monotonic() + 60.0
        # a reader that falls behind loses the oldest frames (history 128): stop once it is quiet
        last, quiet_since = -1, time.monotonic()
        while received[0] < messages and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if received[0] != last:
                last, quiet_since = received[0], time.monotonic()
            elif received[0] and time.monotonic() - quiet_since > 1.0:
                break
        spent = _cpu_s() - first_cpu[0] if first_cpu else float('nan')
        print(f'{1e6 * spent / max(received[0], 1):.1f} {received[0]}', flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    rclpy.get_default_context().destroy()


def message_cost(messages: int, domain_id: int) -> None:
    print(f'\n2. rclpy + Fast DDS, one publisher -> one subscriber, {messages} raw frames each (us of CPU per message)')
    print(f'   {"rate":<16} {"subscriber":<14} {"publisher":>10} {"subscriber":>11} {"received":>9}')
    with tempfile.TemporaryDirectory(prefix='message_cost_') as logs:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        env.setdefault('ROS_LOG_DIR', logs)
        env.setdefault('HOME', logs)
        for rate in RATES_PER_S:
            for kind in ('event', 'polled'):
                args = [str(messages), str(rate)]
                here = os.path.abspath(__file__)
                sub = subprocess.Popen(
                    [sys.executable, here, '--role', kind, *args], env=env, stdout=subprocess.PIPE, text=True
                )
                pub = subprocess.run(
                    [sys.executable, here, '--role', 'pub', *args], env=env, capture_output=True, text=True
                )
                sub_out, _ = sub.communicate(timeout=120)
                pub_us = pub.stdout.strip() or 'failed'
                sub_us, received = [*sub_out.split(), '?', '?'][:2]
                label = f'{rate:.0f} per second'
                kind_label = 'woken per msg' if kind == 'event' else 'polled, 10 ms'
                print(f'   {label:<16} {kind_label:<14} {pub_us:>10} {sub_us:>11} {received:>9}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--messages', type=int, default=1500)
    parser.add_argument('--domain-id', type=int, default=99)
    parser.add_argument('--role', choices=('pub', 'event', 'polled'), help=argparse.SUPPRESS)
    parser.add_argument('role_args', nargs='*', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        _role(args.role, int(args.role_args[0]), float(args.role_args[1]))
        return
    cold_cache_cost()
    message_cost(args.messages, args.domain_id)


if __name__ == '__main__':
    main()
