"""composed: several bench nodes as components of one process, on one executor.

ROS 2 composition for the bench's rclpy nodes: the same node classes that run one per
process under ``ros2 run``, built here side by side in one process, on one executor, with
the same names, parameters and topics. One interpreter, one ``import rclpy``, one set of
kernels and one DDS participant serve them all, so the bench starts in about the time of
one node; the frames still travel over the same topics (rclpy has no intra-process
transport), so the results are those of the separate processes, bit for bit.

    ros2 run piezo_bench composed road_generator quarter_car transducer harvester daq \\
        efficiency_monitor --ros-args --params-file .../config/road.yaml -p autostart:=true

Nodes are named upstream first; they shut down in that order (a recorder last). Parameters
go in per-node sections of a parameters file: a plain ``-p`` reaches every node of the
process. ``piezo-bench run ... --engine composed`` starts this with the run's settings.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

from rclpy.utilities import remove_ros_args

from .bench_node import BenchNode
from .lifecycle import run_nodes

__all__ = ['COMPONENTS', 'component', 'main']

#: The node classes this process can host, by node name: (module of piezo_bench.nodes, class).
COMPONENTS: dict[str, tuple[str, str]] = {
    'road_generator': ('road_generator', 'RoadGeneratorNode'),
    'utm': ('utm', 'UtmNode'),
    'player': ('player', 'PlayerNode'),
    'quarter_car': ('quarter_car', 'QuarterCarNode'),
    'transducer': ('transducer', 'TransducerNode'),
    'harvester': ('harvester', 'HarvesterNode'),
    'daq': ('daq', 'DaqNode'),
    'efficiency_monitor': ('efficiency_monitor', 'EfficiencyMonitorNode'),
    'recorder': ('recorder', 'RecorderNode'),
    'live_view': ('live_view', 'LiveViewNode'),
}


def component(name: str) -> Callable[..., BenchNode]:
    """The node class of ``name``; its module is imported now (a process loads what it hosts)."""
    module, cls = COMPONENTS[name]
    return getattr(importlib.import_module(f'{__package__}.{module}'), cls)  # type: ignore[no-any-return]


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    names = remove_ros_args(argv)[1:]
    unknown = [name for name in names if name not in COMPONENTS]
    if not names or unknown:
        problem = f'unknown node {unknown[0]!r}' if unknown else 'no node to host'
        print(f'composed: error: {problem}; give node names of: {", ".join(COMPONENTS)}', file=sys.stderr)
        return 2
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        print(f'composed: error: node {twice[0]} is named twice; each node runs once', file=sys.stderr)
        return 2
    return run_nodes([(name, component(name)) for name in names], argv)


if __name__ == '__main__':
    raise SystemExit(main())
