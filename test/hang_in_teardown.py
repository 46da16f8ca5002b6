"""A bench node whose DDS teardown hangs: fault injection for the test of the teardown watchdog.

Usage: ``python hang_in_teardown.py MODULE --ros-args ...`` runs the node module ``MODULE``
with ``BenchNode.destroy_node`` replaced by a sleep far beyond the watchdog's limit (the real
hang, a middleware lock inversion in the same call, is rare).
"""

from __future__ import annotations

import runpy
import sys
import time

from piezo_bench.nodes.bench_node import BenchNode
from piezo_bench.nodes.lifecycle import TEARDOWN_TIMEOUT_S


def _hang(self: BenchNode) -> None:
    time.sleep(10 * TEARDOWN_TIMEOUT_S)


if __name__ == '__main__':
    BenchNode.destroy_node = _hang  # type: ignore[method-assign]
    module = sys.argv[1]
    sys.argv = [module, *sys.argv[2:]]
    runpy.run_module(module, run_name='__main__')
