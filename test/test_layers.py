"""The package's layers, from its imports: core (no ROS) <- frames, bag, I/O, contract <- nodes <- bench <- testing.

A module may import from its own layer and the ones below it, never above; ROS (rclpy and the
message packages) only from the nodes and the bench. A node process loads what it runs.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'piezo_bench'
LAYERS = {'core': 0, 'io': 1, 'nodes': 2, 'bench': 3, 'testing': 4}
ROS_MODULES = ('rclpy', 'std_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'rcl_interfaces')


def _layer(module: str) -> str:
    """The layer of ``piezo_bench.X.Y``: its subpackage, or io for the modules at the top."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else 'io'


def _module_name(path: Path) -> str:
    relative = path.relative_to(REPO).with_suffix('')
    parts = list(relative.parts[:-1] if relative.name == '__init__' else relative.parts)
    return '.'.join(parts)


def _imports(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in ``source``, those inside functions too."""
    package = module if is_package else module.rpartition('.')[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[: len(package.split('.')) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            found.append((node.lineno, target))
    return found


def _violations(module: str, source: str, is_package: bool = False) -> list[str]:
    here = _layer(module)
    wrong = []
    for line, target in _imports(source, module, is_package):
        if target.startswith('piezo_bench.') and LAYERS[_layer(target)] > LAYERS[here]:
            wrong.append(f'{module}:{line} ({here}) imports {target} ({_layer(target)})')
        if target.split('.')[0] in ROS_MODULES and LAYERS[here] < LAYERS['nodes']:
            wrong.append(f'{module}:{line} ({here}) imports ROS: {target}')
    return wrong


def test_imports_go_down_the_layers_only() -> None:
    sources = sorted(p for p in PACKAGE.rglob('*.py') if '__pycache__' not in p.parts)
    assert len(sources) > 40
    wrong = [v for p in sources for v in _violations(_module_name(p), p.read_text(), p.name == '__init__.py')]
    assert wrong == []


def test_the_layer_rule_catches_an_arrow_the_wrong_way() -> None:
    source = 'from ..nodes import qos\nimport rclpy\nfrom . import params\nfrom ..frames import Frame\n'
    assert _violations('piezo_bench.core.probe', source) == [
        'piezo_bench.core.probe:1 (core) imports piezo_bench.nodes (nodes)',
        'piezo_bench.core.probe:2 (core) imports ROS: rclpy',
        'piezo_bench.core.probe:4 (core) imports piezo_bench.frames (io)',
    ]
    assert _violations('piezo_bench.bench.probe', source.replace('..nodes', '..bench')) == []
    assert _violations('piezo_bench.bag', 'from .nodes.qos import topic_qos\n') == [
        'piezo_bench.bag:1 (io) imports piezo_bench.nodes.qos (nodes)'
    ]


NODE_MODULES = sorted(
    p.stem
    for p in (PACKAGE / 'nodes').glob('*.py')
    if any(isinstance(n, ast.FunctionDef) and n.name == 'main' for n in ast.parse(p.read_text()).body)
)


@pytest.mark.parametrize('node', NODE_MODULES)
def test_a_node_process_loads_only_what_it_runs(node: str) -> None:
    probe = f'import json, sys; import piezo_bench.nodes.{node}; print(json.dumps(sorted(sys.modules)))'
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, check=True)
    loaded = set(json.loads(done.stdout.strip().splitlines()[-1]))
    assert sorted(m for m in loaded if m.startswith('piezo_bench.bench')) == []  # no CLI, no stack files
    assert 'matplotlib' not in loaded
    assert 'scipy.signal' not in loaded
    if node not in ('recorder', 'player'):  # they read or write bags
        assert 'rosbags' not in loaded
