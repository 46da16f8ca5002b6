"""The package as ROS and pip see it: one executable per node, the ament_python layout, and
the two non-editable installs, each used alone from outside the checkout.

The README's editable set-up hides a module or data file that an install leaves out, so
the install tests build the package as the README's "Installs" section does — a wheel into
a fresh virtual environment of the pinned requirements, and a normal ``colcon build`` of a
copy in a workspace — and run it from each install alone: from a folder outside the
checkout, with nothing of the checkout importable.
"""

from __future__ import annotations

import ast
import configparser
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import read_latched

from piezo_bench.bench.runner import PIPELINES

REPO = Path(__file__).resolve().parents[1]


def _declared_nodes() -> list[str]:
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', '') == 'NODES' for t in node.targets):
            return [ast.literal_eval(e) for e in node.value.elts]  # type: ignore[attr-defined]
    raise AssertionError('setup.py declares no NODES')


def test_every_node_module_is_an_executable() -> None:
    """A module of ``piezo_bench/nodes`` with a ``main()`` is a node; the others are its parts."""

    def has_main(path: Path) -> bool:
        return any(isinstance(n, ast.FunctionDef) and n.name == 'main' for n in ast.parse(path.read_text()).body)

    modules = sorted(p.stem for p in (REPO / 'piezo_bench' / 'nodes').glob('*.py') if has_main(p))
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


PACKAGE = 'piezo_bench'
IGNORED = (
    '.git',
    '.venv',
    '__pycache__',
    'build',
    'install',
    'log',
    'runs',
    '*.egg-info',
    '.*_cache',
    '*.nb[ic]',
    '*.so',
)


def _copy_checkout(dest: Path) -> Path:
    """The files a commit of the checkout holds (tracked, or new and not ignored), copied to ``dest``."""
    listed = subprocess.run(
        ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
        cwd=REPO,
        capture_output=True,
        check=False,
    )
    if listed.returncode != 0:  # not a git checkout (an unpacked archive): copy the tree itself
        shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*IGNORED))
        return dest
    for name in filter(None, listed.stdout.decode().split('\0')):
        source = REPO / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    return dest


def _run(cmd: list[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, **kwargs)  # type: ignore[call-overload]
    assert done.returncode == 0, f'{cmd[:3]} failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}'
    return done  # type: ignore[no-any-return]


def _fresh_venv(path: Path, *extra: str) -> Path:
    """A new virtual environment with the pinned requirements (pip takes them from its cache)."""
    _run([sys.executable, '-m', 'venv', str(path)])
    pip = [str(path / 'bin' / 'python'), '-m', 'pip', 'install', '-q', '--disable-pip-version-check', '--no-compile']
    _run([*pip, '-r', str(REPO / 'requirements.txt'), *extra])
    return path / 'bin' / 'python'


def _bare_environment() -> dict[str, str]:
    """This process's environment less everything that points at the checkout or its venv."""
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV', 'PYTHONHOME')}
    ours = str(Path(sys.executable).parent)
    env['PATH'] = os.pathsep.join(p for p in env.get('PATH', '').split(os.pathsep) if p and p != ours)
    return env


@dataclass
class Install:
    """One non-editable install: its interpreter, its environment, and where ROS finds its parts."""

    kind: str
    python: Path
    env: dict[str, str]
    executables: Path  # where `ros2 run piezo_bench NAME` (or the venv's PATH) finds the executables
    share: Path  # where the package's shared files are installed
    site: Path  # the installed Python package's folder

    def environment(self, ros_env: dict[str, str], home: Path) -> dict[str, str]:
        keys = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR')
        return {**self.env, **{k: ros_env[k] for k in keys}, 'HOME': str(home)}


@pytest.fixture(scope='module')
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pip wheel .`` of a copy of the checkout."""
    root = tmp_path_factory.mktemp('wheel_build')
    source = _copy_checkout(root / 'source')
    command = [sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps', '--no-build-isolation', '-w', str(root)]
    _run([*command, '.'], cwd=source)
    (built,) = root.glob('piezo_bench-*.whl')
    return built


@pytest.fixture(scope='module')
def wheel_install(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Install:
    """The wheel, installed with the pinned requirements into a new venv."""
    venv = tmp_path_factory.mktemp('wheel_install') / 'venv'
    python = _fresh_venv(venv, str(wheel))
    env = _bare_environment()
    env['PATH'] = os.pathsep.join([str(venv / 'bin'), env['PATH']])
    (site,) = venv.glob(f'lib/python*/site-packages/{PACKAGE}')
    return Install('wheel', python, env, venv / 'bin', venv / 'share' / PACKAGE, site)


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Install:
    """A normal ``colcon build`` (no ``--symlink-install``) of a copy of the checkout in a new workspace."""
    root = tmp_path_factory.mktemp('colcon')
    python = _fresh_venv(root / 'venv')  # the pinned requirements, colcon among them; no piezo_bench
    workspace = root / 'ws'
    _copy_checkout(workspace / 'src' / PACKAGE)
    _run([str(python.parent / 'colcon'), 'build', '--event-handlers', 'console_cohesion-'], cwd=workspace)
    # `source install/setup.bash`, as a ROS user does, and keep the environment it makes
    sourced = _run(
        ['bash', '-c', f'source {workspace}/install/setup.bash && env -0'], cwd=root, env=_bare_environment()
    )
    env = dict(line.split('=', 1) for line in sourced.stdout.split('\0') if '=' in line)
    prefix = workspace / 'install' / PACKAGE
    (site,) = prefix.glob(f'lib/python*/site-packages/{PACKAGE}')
    return Install('colcon', python, env, prefix / 'lib' / PACKAGE, prefix / 'share' / PACKAGE, site)


@pytest.fixture(params=['wheel', 'colcon'])
def install(request: pytest.FixtureRequest) -> Install:
    return request.getfixturevalue(f'{request.param}_install')  # type: ignore[no-any-return]


def test_every_source_folder_is_a_package() -> None:
    """``find_packages`` skips a folder without ``__init__.py``: a wheel would lack its modules."""
    folders = {p.parent for p in (REPO / PACKAGE).rglob('*.py') if '__pycache__' not in p.parts}
    assert sorted(str(f.relative_to(REPO)) for f in folders if not (f / '__init__.py').is_file()) == []


def test_the_wheel_holds_every_module_and_shared_file(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {str(p.relative_to(REPO)) for p in (REPO / PACKAGE).rglob('*.py') if '__pycache__' not in p.parts}
    assert sorted(modules - names) == []
    data = f'piezo_bench-0.1.0.data/data/share/{PACKAGE}'
    shared = ['package.xml', *(str(p.relative_to(REPO)) for d in ('config', 'launch') for p in (REPO / d).iterdir())]
    assert sorted(f for f in shared if f'{data}/{f}' not in names) == []
    assert f'piezo_bench-0.1.0.data/data/share/ament_index/resource_index/packages/{PACKAGE}' in names


def test_the_install_is_used_alone(install: Install, tmp_path: Path) -> None:
    """From outside the checkout, ``piezo_bench`` and its shared files come from the install."""
    probe = (
        'import json, sys, piezo_bench, piezo_bench.nodes.transducer; from piezo_bench.share import share_dir; '
        'from piezo_bench.core.kernels import KERNELS, _module; '
        'print(json.dumps([piezo_bench.__file__, str(share_dir()), KERNELS, _module.__file__, "numba" in sys.modules]))'
    )
    done = _run([str(install.python), '-c', probe], cwd=tmp_path, env=install.env)
    module, share, kernels, kernels_file, numba_imported = json.loads(done.stdout)
    # setup.py compiled the kernels into the install: a node loads them without numba
    assert (kernels, Path(kernels_file).parent, numba_imported) == ('compiled at install', install.site / 'core', False)
    assert Path(module).parent == install.site
    assert Path(share) == install.share
    assert not Path(module).is_relative_to(REPO)
    shipped = {str(p.relative_to(REPO)) for folder in ('config', 'launch') for p in (REPO / folder).iterdir()}
    installed = {
        str(p.relative_to(install.share)) for folder in ('config', 'launch') for p in (install.share / folder).iterdir()
    }
    assert sorted(shipped ^ installed) == []
    if install.kind == 'colcon':  # what `ros2 pkg prefix --share piezo_bench` says
        ament = 'from ament_index_python.packages import get_package_share_directory as g; print(g("piezo_bench"))'
        assert _run([str(install.python), '-c', ament], cwd=tmp_path, env=install.env).stdout.strip() == share
        executables = sorted(p.name for p in install.executables.iterdir())
        assert executables == sorted([*_declared_nodes(), 'piezo-bench'])


def test_an_installed_node_runs_from_its_executable_with_the_shipped_parameters(
    install: Install, ros_env: dict[str, str], tmp_path: Path
) -> None:
    """`ros2 run piezo_bench harvester --ros-args --params-file <share>/config/road.yaml`."""
    from std_msgs.msg import String

    params = install.share / 'config' / 'road.yaml'
    command = [str(install.executables / 'harvester'), '--ros-args', '--params-file', str(params)]
    env = install.environment(ros_env, tmp_path)
    law, proc, output = read_latched(env, command, '/load/law', String, cwd=tmp_path, keep_running_s=3.0)
    assert json.loads(law.data)['resistance_ohm'] == pytest.approx(51430.0)  # road.yaml's 51.43 kOhm reached the node
    assert proc.returncode == 0, output
    assert 'Traceback' not in output


def test_piezo_bench_runs_a_road_from_the_install(install: Install, ros_env: dict[str, str], tmp_path: Path) -> None:
    report_path = tmp_path / 'road.json'
    command = [
        str(install.executables / 'piezo-bench'),
        'run',
        'road',
        '--duration-s',
        '3',
        '--report-json',
        str(report_path),
    ]
    done = _run(command, cwd=tmp_path, env=install.environment(ros_env, tmp_path), timeout=300)
    assert 'Traceback' not in done.stderr
    report = json.loads(report_path.read_text())
    assert (report['scenario'], report['engine'], report['duration_s']) == ('road', 'nodes', 3.0)
    figures = [report[kind][name] for kind in ('ideal', 'measured') for name in ('P_ele_W', 'P_mec_in_W', 'eta_NP')]
    assert all(math.isfinite(v) and v > 0.0 for v in figures), figures
    assert report['energy_balance']['relative_residual'] < 5e-3
    # the composed bench from the same install: its process module ships too, and it computes the same
    composed_path = tmp_path / 'road_composed.json'
    command[-1] = str(composed_path)
    done = _run(
        [*command, '--engine', 'composed'], cwd=tmp_path, env=install.environment(ros_env, tmp_path), timeout=300
    )
    assert 'Traceback' not in done.stderr
    composed = json.loads(composed_path.read_text())
    assert composed['engine'] == 'composed'
    assert (composed['ideal'], composed['measured']) == (report['ideal'], report['measured'])


def _read_only(folder: Path, command: list[str]) -> list[str]:
    """``command`` with ``folder`` mounted read-only in a private mount namespace (root) or made read-only."""
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && exec "$@"'
    return ['unshare', '--mount', 'sh', '-c', script, str(folder), *command]


def _cache_files(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob('*.nb[ic]')}


def test_a_read_only_install_compiles_nothing_and_the_jit_caches_once(
    wheel_install: Install, ros_env: dict[str, str], tmp_path: Path
) -> None:
    """A system install that the user cannot write to: its kernels were compiled when it was
    built, so a run writes no cache anywhere; numba's JIT (the fallback,
    ``PIEZO_BENCH_KERNELS=jit``) cannot cache beside the modules and caches in ~/.cache once."""
    for stale in wheel_install.site.rglob('*.nb[ic]'):  # left by the other tests, which run it writable
        stale.unlink()
    home = tmp_path / 'home'
    home.mkdir()
    env = wheel_install.environment(ros_env, home)
    command = [str(wheel_install.executables / 'piezo-bench'), 'run', 'utm', '--duration-s', '1']
    if os.geteuid() == 0:
        probe = subprocess.run(_read_only(wheel_install.site, ['true']), capture_output=True, text=True, check=False)
        if probe.returncode != 0:
            pytest.skip(f'cannot mount the install read-only here: {probe.stderr.strip()}')
        command = _read_only(wheel_install.site, command)
    else:
        for path in [wheel_install.site, *wheel_install.site.rglob('*')]:
            path.chmod(path.stat().st_mode & ~0o222)
    jit = {**env, 'PIEZO_BENCH_KERNELS': 'jit'}
    try:
        _run(command, cwd=tmp_path, env=env, timeout=300)
        compiled = _cache_files(home)
        _run(command, cwd=tmp_path, env=jit, timeout=300)
        first = _cache_files(home)
        _run(command, cwd=tmp_path, env=jit, timeout=300)
        second = _cache_files(home)
    finally:
        if os.geteuid() != 0:
            for path in [wheel_install.site, *wheel_install.site.rglob('*')]:
                path.chmod(path.stat().st_mode | 0o200)
    assert compiled == {}  # the compiled kernels: nothing to cache
    assert any(name.endswith('.nbi') for name in first), 'the JIT cached no kernel under ~/.cache/numba'
    assert second == first  # the JIT's second start compiled nothing: no cache file added or rewritten
    assert _cache_files(wheel_install.site) == {}


def _launched_executables(launch_file: Path) -> set[str]:
    """The executables a launch file starts: ``executable=`` literals and the ``NODES`` list it loops over."""
    tree = ast.parse(launch_file.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', '') == 'NODES' for t in node.targets):
            names.update(ast.literal_eval(node.value))
        if isinstance(node, ast.keyword) and node.arg == 'executable' and isinstance(node.value, ast.Constant):
            names.add(node.value.value)
    return names


@pytest.mark.parametrize('scenario', sorted(PIPELINES))
def test_the_launch_files_start_installed_executables(scenario: str) -> None:
    """Each scenario's launch file starts exactly the nodes of its bench, each one `setup.py` installs."""
    launched = _launched_executables(REPO / 'launch' / f'{scenario}.launch.py')
    assert launched <= set(_declared_nodes())
    assert launched == set(PIPELINES[scenario])


def test_the_checkout_is_its_own_share_folder() -> None:
    from piezo_bench.share import config_dir, share_dir, share_file

    assert share_dir() == REPO  # the editable set-up: the checkout has the share/piezo_bench layout
    assert share_file('config', 'road.yaml') == config_dir() / 'road.yaml'


def test_missing_shared_files_are_one_line_errors_that_say_where_it_looked(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from piezo_bench import share
    from piezo_bench.bench.cli import main

    places = [('the install prefix', tmp_path / 'share' / PACKAGE), ('the ament index', None)]
    monkeypatch.setattr(share, '_places', lambda: iter(places))
    share.share_dir.cache_clear()
    try:
        assert main(['run', 'road', '--duration-s', '1']) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1, err
        assert err.startswith('piezo-bench: error: cannot find the files of piezo_bench')
        assert f'the install prefix ({tmp_path / "share" / PACKAGE})' in err
        assert 'the ament index (none)' in err
        (tmp_path / 'share' / PACKAGE).mkdir(parents=True)
        (tmp_path / 'share' / PACKAGE / 'package.xml').write_text('<package/>')
        share.share_dir.cache_clear()
        with pytest.raises(share.PackageDataError, match=r'^config/road.yaml is not installed: no '):
            share.share_file('config', 'road.yaml')
    finally:
        share.share_dir.cache_clear()


def test_a_users_bench_test_passes_from_the_wheel(
    wheel_install: Install, ros_env: dict[str, str], tmp_path: Path
) -> None:
    """examples/test_with_bench.py, as a user runs it: the bench fixture comes from the wheel's
    pytest11 entry point, the outside harvester imports the installed contract and codec."""
    for name in ('my_harvester.py', 'test_with_bench.py'):
        shutil.copy(REPO / 'examples' / name, tmp_path / name)
    env = {k: v for k, v in wheel_install.environment(ros_env, tmp_path).items() if not k.startswith('PYTEST')}
    command = [str(wheel_install.python), '-m', 'pytest', '-q', '-p', 'no:cacheprovider', 'test_with_bench.py']
    done = _run(command, cwd=tmp_path, env=env, timeout=600)
    assert '2 passed' in done.stdout, done.stdout


def test_after_compile_kernels_no_run_compiles_anything(ros_env: dict[str, str], tmp_path: Path) -> None:
    """Where numba compiles the kernels (no compiled module), `compile_kernels` does it at once:
    afterwards neither engine nor any node adds a kernel to numba's cache."""
    source = _copy_checkout(tmp_path / 'source')
    # the checkout on PYTHONPATH, not built: numba's JIT serves (the fallback of any install)
    env = {**ros_env, 'PYTHONPATH': str(source), 'HOME': str(tmp_path), 'PIEZO_BENCH_KERNELS': 'jit'}
    python = [sys.executable, '-c']
    _run([*python, 'from piezo_bench.core import compile_kernels; compile_kernels()'], cwd=source, env=env)
    cache = source / PACKAGE / 'core' / '__pycache__'
    compiled = _cache_files(cache)
    assert any(name.endswith('.nbi') for name in compiled)
    cli = [sys.executable, '-m', 'piezo_bench.bench.cli', 'run']
    runs = (
        ['road', '--duration-s', '2'],
        ['utm', '--duration-s', '1'],
        ['road', '--engine', 'inprocess'],
        ['utm', '--duration-s', '1', '--circuit', 'bridge'],  # the circuits' kernel, in the transducer node
        ['road', '--engine', 'inprocess', '--duration-s', '2', '--circuit', 'sshi_parallel', '--sensor-node'],
    )
    for run in runs:
        _run([*cli, *run], cwd=source, env=env, timeout=300)
    assert _cache_files(cache) == compiled  # no kernel compiled, no index rewritten
