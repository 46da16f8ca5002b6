"""The package as ROS and pip see it: one executable per node, the ament_python layout."""

from __future__ import annotations

import ast
import configparser
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _declared_nodes() -> list[str]:
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', '') == 'NODES' for t in node.targets):
            return [ast.literal_eval(e) for e in node.value.elts]  # type: ignore[attr-defined]
    raise AssertionError('setup.py declares no NODES')


def test_every_node_module_is_an_executable() -> None:
    modules = sorted(
        p.stem
        for p in (REPO / 'piezo_bench' / 'nodes').glob('*.py')
        if p.stem not in ('__init__', 'plumbing', 'source')
    )
    assert sorted(_declared_nodes()) == modules


def test_the_executables_are_installed_beside_the_interpreter() -> None:
    bin_dir = Path(sys.executable).parent
    missing = [name for name in [*_declared_nodes(), 'piezo-bench'] if shutil.which(name, path=str(bin_dir)) is None]
    assert missing == []


def test_ament_python_layout() -> None:
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'setup.cfg')
    assert cfg['develop']['script_dir'] == '$base/lib/piezo_bench'
    assert cfg['install']['install_scripts'] == '$base/lib/piezo_bench'
    assert (REPO / 'resource' / 'piezo_bench').is_file()
    assert '<build_type>ament_python</build_type>' in (REPO / 'package.xml').read_text()
    assert (REPO / 'config' / 'road.yaml').is_file()
    assert (REPO / 'config' / 'utm.yaml').is_file()
