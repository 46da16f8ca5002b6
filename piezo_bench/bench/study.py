"""Study files: the cells of a sweep, every one a `RunConfig`, checked before anything runs.

A study (YAML) names a scenario, the settings every cell shares (``fixed``), the **grid axes**
(every combination of their values is run) and the **random axes** (Monte Carlo: ``samples``
draws of each, from a seeded distribution, crossed with the grid: every grid cell sees the
same draws, so two grid cells differ only by their grid values). An axis is any option of
``piezo-bench run``, spelt as in `RunConfig` (``road_class``, ``speed_kmh``, ``load_kohm``,
``circuit``, ``gamma``, ...), or a stack parameter ``stack.<name>`` (Table 5's
``coupling_n_per_v``, ``capacitance_f``, ...) on top of ``stack_params: FILE``.

A study with several scenarios (``paper``: steps, sines and roads) lists ``parts:``, each a
study of its own. ``outputs:`` lists the report figures to keep (default: all of them).

Every cell's configuration is built and checked here, so a misspelt axis or an impossible
value (a class Z road, a negative draw of a capacitance) is one line naming it, before any
run starts. A cell's key is a hash of its part and draw, its whole configuration, the
contents of the files it reads and the package's version: ``sweep --resume`` skips the keys
already stored.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np

from .. import __version__
from ..core.efficiency import EnergyBalance, PowerFigures
from ..core.errors import ParameterError
from ..core.params import TransducerParams
from ..csvio import InputFileError
from ..jsonio import json_safe
from .scenario import RunConfig
from .stack_params import read_stack_params, read_yaml

__all__ = [
    'AXES',
    'CIRCUIT_FIGURES',
    'DISTRIBUTIONS',
    'FIGURES',
    'INTEGER_FIGURES',
    'Cell',
    'RandomAxis',
    'Study',
    'StudyPart',
    'cell_inputs',
    'expand',
    'file_digests',
    'identity_of',
    'input_columns',
    'load_study',
    'parse_study',
    'report_figures',
]

# RunConfig fields that are not axes: the scenario is the part's, the stack is built from
# stack_params and stack.*, and a sweep's cells run as fast as they can
_NOT_AXES = ('scenario', 'stack', 'real_time')
_FILE_AXES = ('road_profile', 'profile', 'stack_params')
_STACK_SCALARS = ('mass_kg', 'damping_n_s_per_m', 'stiffness_n_per_m', 'capacitance_f', 'coupling_n_per_v')
_CONFIG_TYPES = get_type_hints(RunConfig)
AXES: tuple[str, ...] = (
    *(f.name for f in dataclasses.fields(RunConfig) if f.name not in _NOT_AXES),
    'stack_params',
    *(f'stack.{name}' for name in _STACK_SCALARS),
)
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    'normal': ('mean', 'std'),
    'uniform': ('low', 'high'),
    'log-normal': ('median', 'sigma'),  # ln(x) ~ N(ln(median), sigma^2)
}
# the report's figures, by their column names (circuit.*: only in runs with a circuit)


def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


CIRCUIT_FIGURES = (
    'P_into_storage_W',
    'P_dc_load_W',
    'P_diodes_W',
    'P_switch_W',
    'storage_voltage_V',
    'sensor_wakes',
    'sensor_wakes_per_min',
    'energy_balance.electrical_J',
    'energy_balance.dc_load_J',
    'energy_balance.diodes_J',
    'energy_balance.switch_J',
    'energy_balance.storage_change_J',
    'energy_balance.inductor_change_J',
    'energy_balance.residual_J',
    'energy_balance.relative_residual',
)
FIGURES: tuple[str, ...] = (
    'samples',
    *(f'ideal.{name}' for name in _field_names(PowerFigures)),
    *(f'measured.{name}' for name in _field_names(PowerFigures)),
    *(f'energy_balance.{name}' for name in _field_names(EnergyBalance)),
    *(f'circuit.{name}' for name in CIRCUIT_FIGURES),
)

INTEGER_FIGURES = frozenset(('samples', 'ideal.cycles', 'measured.cycles', 'circuit.sensor_wakes'))


def input_columns() -> dict[str, type]:
    """The input columns of a row (`cell_inputs`) and their Python types (``list``: of floats)."""
    columns: dict[str, type] = {}
    for f in dataclasses.fields(RunConfig):
        if f.name == 'stack':
            continue
        hint = _CONFIG_TYPES[f.name]
        columns[f.name] = next(t for t in getattr(hint, '__args__', (hint,)) if t is not type(None))
    columns.update({f'stack.{name}': float for name in _STACK_SCALARS})
    columns.update({'stack.hysteresis.thresholds_v': list, 'stack.hysteresis.slopes_f': list, 'stack_params': str})
    return columns


@dataclass(frozen=True)
class RandomAxis:
    """A Monte Carlo axis: ``distribution`` with its two parameters (see `DISTRIBUTIONS`)."""

    name: str
    distribution: str
    parameters: tuple[float, float]

    def draw(self, study_seed: int, samples: int) -> tuple[float, ...]:
        """The axis's ``samples`` draws: the same for the same study seed, whatever other
        axes the study has (each axis has its own stream, keyed by its name)."""
        rng = np.random.default_rng([study_seed, zlib.crc32(self.name.encode())])
        a, b = self.parameters
        if self.distribution == 'normal':
            values = rng.normal(a, b, samples)
        elif self.distribution == 'uniform':
            values = rng.uniform(a, b, samples)
        else:
            values = rng.lognormal(math.log(a), b, samples)
        return tuple(float(v) for v in values)


@dataclass(frozen=True)
class StudyPart:
    """One scenario of a study: its fixed settings, grid axes and random axes."""

    name: str
    scenario: str
    fixed: Mapping[str, Any]
    grid: Mapping[str, tuple[Any, ...]]
    random: tuple[RandomAxis, ...]
    samples: int

    @property
    def cells(self) -> int:
        return math.prod(len(values) for values in self.grid.values()) * (self.samples if self.random else 1)


@dataclass(frozen=True)
class Study:
    """A whole study file, parsed and checked."""

    name: str
    parts: tuple[StudyPart, ...]
    seed: int
    outputs: tuple[str, ...] | None
    base_dir: Path  # files the study names are relative to its folder
    source: str = 'study'  # where it came from, for messages

    @property
    def cells(self) -> int:
        return sum(part.cells for part in self.parts)

    def describe(self, with_files: bool = False) -> dict[str, Any]:
        """What the summary needs of the study: its parts and their axes (stored beside the
        rows); ``with_files``: and a hash of each file it names (`file_digests`)."""
        described = self._describe()
        if with_files:
            described['files'] = file_digests(self)
        return described

    def _describe(self) -> dict[str, Any]:
        return {
            'name': self.name,
            'seed': self.seed,
            'outputs': None if self.outputs is None else list(self.outputs),
            'parts': [
                {
                    'name': part.name,
                    'scenario': part.scenario,
                    'fixed': dict(part.fixed),
                    'grid': {axis: list(values) for axis, values in part.grid.items()},
                    'random': [
                        {'name': a.name, 'distribution': a.distribution, 'parameters': list(a.parameters)}
                        for a in part.random
                    ],
                    'samples': part.samples,
                }
                for part in self.parts
            ],
        }


@dataclass(frozen=True)
class Cell:
    """One run of a study: its place, the axis values that made it, and its configuration."""

    index: int
    part: str
    values: Mapping[str, Any]  # grid and random axis values, by axis name
    sample: int | None  # the Monte Carlo draw (None without random axes)
    config: RunConfig
    key: str


def load_study(path: str | Path) -> Study:
    """Read and check a study file; a one-line `InputFileError` or `ParameterError` names the problem."""
    path = Path(path)
    document = read_yaml(path, 'study')
    return parse_study(document, path.parent.resolve(), str(path), default_name=path.stem)


def parse_study(document: Any, base_dir: Path, where: str = 'study', default_name: str = 'study') -> Study:
    """A study from its YAML document; files it names are relative to ``base_dir``."""
    top = _mapping(document, where, 'the study')
    _known_keys(top, ('name', 'seed', 'outputs', 'parts', 'scenario', 'fixed', 'grid', 'random'), where, 'study')
    seed = _integer(top.get('seed', 0), where, 'seed')
    if seed < 0:
        msg = f'{where}: seed must be >= 0 (it seeds the draws), got {seed}'
        raise ParameterError(msg)
    outputs = _outputs(top.get('outputs'), where)
    if 'parts' in top:
        if any(k in top for k in ('scenario', 'fixed', 'grid', 'random')):
            msg = f'{where}: give either parts: or one scenario:, fixed:, grid:, random:, not both'
            raise InputFileError(msg)
        parts_doc = _mapping(top['parts'], where, 'parts')
        if not parts_doc:
            msg = f'{where}: parts: is empty'
            raise InputFileError(msg)
        parts = tuple(_part(str(name), _mapping(doc, where, f'part {name}'), where) for name, doc in parts_doc.items())
    else:
        single = {k: v for k, v in top.items() if k in ('scenario', 'fixed', 'grid', 'random')}
        parts = (_part('main', single, where),)
    study = Study(str(top.get('name', default_name)), parts, seed, outputs, base_dir, where)
    if study.cells == 0:
        msg = f'{where}: the study has no cells (a grid axis with no values)'
        raise InputFileError(msg)
    return study


def expand(study: Study) -> list[Cell]:
    """Every cell of ``study``, in order (parts, then the grid as written, then the draws), each
    checked; the first impossible one is a one-line `ParameterError` naming its axis values."""
    cells: list[Cell] = []
    files: dict[Path, str] = {}
    stacks: dict[str, TransducerParams] = {}  # each stack file read once, however many cells use it
    for part in study.parts:
        draws = {axis.name: axis.draw(study.seed, part.samples) for axis in part.random}
        samples: list[int | None] = list(range(part.samples)) if part.random else [None]
        names = list(part.grid)
        for combination in itertools.product(*part.grid.values()):
            for sample in samples:
                values = dict(zip(names, combination, strict=True))
                if sample is not None:
                    values.update({name: draw[sample] for name, draw in draws.items()})
                config, used_files = _config(study, part, values, stacks)
                key = _cell_key(part.name, sample, config, [_file_digest(study, p, files) for p in used_files])
                cells.append(Cell(len(cells), part.name, values, sample, config, key))
    seen: dict[str, Cell] = {}
    for cell in cells:
        if cell.key in seen:  # cannot happen with distinct grid values; a row is one cell's
            msg = f'{study.source}: cells {seen[cell.key].index} and {cell.index} are the same run ({cell.values})'
            raise ParameterError(msg)
        seen[cell.key] = cell
    return cells


def cell_inputs(config: RunConfig) -> dict[str, Any]:
    """Every input of a run as flat columns: the `RunConfig` fields, the stack's as ``stack.*``."""
    stack = config.stack or TransducerParams()
    inputs = {name: getattr(config, name) for name in (f.name for f in dataclasses.fields(RunConfig))}
    del inputs['stack']
    inputs['duration_s'] = config.resolved_duration_s()
    for name in _STACK_SCALARS:
        inputs[f'stack.{name}'] = float(getattr(stack, name))
    inputs['stack.hysteresis.thresholds_v'] = [float(v) for v in stack.hysteresis.thresholds_v]
    inputs['stack.hysteresis.slopes_f'] = [float(v) for v in stack.hysteresis.slopes_f]
    return inputs


def report_figures(report: Mapping[str, Any], outputs: tuple[str, ...] | None = None) -> dict[str, Any]:
    """A run's report as flat figure columns (``measured.P_ele_W``, ...): every one of `FIGURES`
    (``None`` where the run has none, e.g. per-cycle figures of a road), or ``outputs``."""
    flat: dict[str, Any] = {'samples': report['samples']}
    for section in ('ideal', 'measured', 'energy_balance', 'circuit'):
        figures = report.get(section) or {}
        if section == 'circuit':  # its name and parameters are inputs, in their own columns
            figures = {k: v for k, v in figures.items() if k not in ('name', 'parameters')}
        _flatten(figures, section, flat)
    return {name: flat.get(name) for name in (FIGURES if outputs is None else outputs)}


def _flatten(section: Mapping[str, Any], prefix: str, into: dict[str, Any]) -> None:
    for name, value in section.items():
        if isinstance(value, Mapping):
            _flatten(value, f'{prefix}.{name}', into)
        else:
            into[f'{prefix}.{name}'] = value


# --- parsing ------------------------------------------------------------------------------


def _part(name: str, doc: Mapping[str, Any], where: str) -> StudyPart:
    here = where if name == 'main' else f'{where}: part {name}'
    _known_keys(doc, ('scenario', 'fixed', 'grid', 'random'), here, 'part')
    scenario = doc.get('scenario', 'road')
    if scenario not in ('road', 'utm'):
        msg = f'{here}: scenario must be road or utm, got {scenario!r}'
        raise ParameterError(msg)
    fixed = {
        axis: _value(axis, value, here, 'fixed')
        for axis, value in _mapping(doc.get('fixed', {}), here, 'fixed').items()
    }
    grid: dict[str, tuple[Any, ...]] = {}
    for axis, values in _mapping(doc.get('grid', {}), here, 'grid').items():
        if not isinstance(values, list):
            values = [values]
        grid[axis] = tuple(_value(axis, v, here, 'grid') for v in values)
        if len(set(map(repr, grid[axis]))) != len(grid[axis]):
            msg = f'{here}: grid axis {axis} lists a value twice: {list(values)}'
            raise ParameterError(msg)
    random_doc = _mapping(doc.get('random', {}), here, 'random')
    _known_keys(random_doc, ('samples', 'axes'), here, 'random')
    axes = tuple(
        _random_axis(axis, spec, here)
        for axis, spec in _mapping(random_doc.get('axes', {}), here, 'random.axes').items()
    )
    samples = _integer(random_doc.get('samples', 1 if not axes else None), here, 'random.samples')
    if samples < 1:
        msg = f'{here}: random.samples must be >= 1, got {samples}'
        raise ParameterError(msg)
    taken: dict[str, str] = {}
    for kind, names in (('fixed', fixed), ('grid', grid), ('random', [a.name for a in axes])):
        for axis in names:
            if axis in taken:
                msg = f'{here}: {axis} is both a {taken[axis]} setting and a {kind} axis'
                raise ParameterError(msg)
            taken[axis] = kind
    return StudyPart(name, scenario, fixed, grid, axes, samples)


def _random_axis(axis: str, spec: Any, where: str) -> RandomAxis:
    _axis_name(axis, where, 'random')
    if not axis.startswith('stack.') and float not in getattr(_CONFIG_TYPES[axis], '__args__', (_CONFIG_TYPES[axis],)):
        msg = f'{where}: random axis {axis} is not a number option (draws are real numbers)'
        raise ParameterError(msg)
    spec = _mapping(spec, where, f'random axis {axis}')
    distribution = spec.get('distribution')
    if distribution not in DISTRIBUTIONS:
        msg = (
            f'{where}: random axis {axis}: distribution must be one of {", ".join(DISTRIBUTIONS)}, got {distribution!r}'
        )
        raise ParameterError(msg)
    names = DISTRIBUTIONS[distribution]
    _known_keys(spec, ('distribution', *names), where, f'random axis {axis} ({distribution})')
    values = []
    for name in names:
        if name not in spec:
            msg = f'{where}: random axis {axis} ({distribution}) needs {" and ".join(names)}'
            raise ParameterError(msg)
        value = _number(spec[name])
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            msg = f'{where}: random axis {axis}: {name} must be a finite number, got {value!r}'
            raise ParameterError(msg)
        values.append(float(value))
    a, b = values
    if (distribution == 'normal' and b < 0) or (distribution == 'log-normal' and (a <= 0 or b < 0)):
        msg = (
            f'{where}: random axis {axis}: {"std" if distribution == "normal" else "median > 0 and sigma"} must be >= 0'
        )
        raise ParameterError(msg)
    if distribution == 'uniform' and not a < b:
        msg = f'{where}: random axis {axis}: uniform needs low < high, got {a} and {b}'
        raise ParameterError(msg)
    return RandomAxis(axis, distribution, (a, b))


def _did_you_mean(name: Any, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(str(name), known, n=1)
    return f' (did you mean {close[0]}?)' if close else ''


def _axis_name(axis: Any, where: str, kind: str) -> str:
    if axis not in AXES:
        msg = f'{where}: {kind} axis {axis!r} is not a run option{_did_you_mean(axis, AXES)}'
        raise ParameterError(msg)
    return str(axis)


def _value(axis: Any, value: Any, where: str, kind: str) -> Any:
    """``value`` in the type `RunConfig` takes for ``axis`` (YAML's 50 for a float is 50.0)."""
    axis = _axis_name(axis, where, kind)
    wanted = float if axis.startswith('stack.') else _CONFIG_TYPES.get(axis, str)
    choices = getattr(wanted, '__args__', (wanted,))  # float | None: (float, NoneType)
    if value is None and type(None) in choices:
        return None
    base = next(t for t in choices if t is not type(None))
    bad = f'{where}: {kind} {axis} = {value!r}: not {_TYPE_NAMES.get(base, base.__name__)}'
    if base is float:
        value = _number(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(bad)
        return float(value)
    if base is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise ParameterError(bad)
        return int(value)
    if base is bool:
        if not isinstance(value, bool):
            raise ParameterError(bad)
        return value
    if not isinstance(value, str):
        raise ParameterError(bad)
    return value


def _number(value: Any) -> Any:
    """YAML 1.1 reads ``3e-6`` (no dot) as a text: take it as the number it is."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


_TYPE_NAMES = {float: 'a number', int: 'an integer', bool: 'true or false', str: 'a text'}


def _outputs(value: Any, where: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not value:
        msg = f'{where}: outputs: must be a list of report figures, e.g. [measured.P_ele_W]'
        raise InputFileError(msg)
    for name in value:
        if name not in FIGURES:
            msg = f'{where}: output {name!r} is not a report figure{_did_you_mean(name, FIGURES)}'
            raise ParameterError(msg)
    return tuple(value)


def _mapping(value: Any, where: str, what: str) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        msg = f'{where}: {what} must be a mapping, got {type(value).__name__}'
        raise InputFileError(msg)
    return value


def _known_keys(doc: Mapping[str, Any], known: tuple[str, ...], where: str, what: str) -> None:
    for key in doc:
        if key not in known:
            msg = f'{where}: unknown {what} key {key!r}{_did_you_mean(key, known)}; known: {", ".join(known)}'
            raise InputFileError(msg)


def _integer(value: Any, where: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        msg = f'{where}: {what} must be an integer, got {value!r}'
        raise ParameterError(msg)
    return value


# --- cells ---------------------------------------------------------------------------------


def _config(
    study: Study, part: StudyPart, values: Mapping[str, Any], stacks: dict[str, TransducerParams]
) -> tuple[RunConfig, list[Path]]:
    """The cell's `RunConfig` and the files it reads; an impossible cell names its values."""
    settings = {**part.fixed, **values}
    here = ('cell ' + ', '.join(f'{k}={v!r}' for k, v in values.items())) if values else 'fixed'
    files = []
    for axis in _FILE_AXES:
        if settings.get(axis) is not None:
            settings[axis] = str((study.base_dir / settings[axis]).resolve())
            files.append(Path(settings[axis]))
    try:
        stack_file = settings.pop('stack_params', None)
        stack_values = {k.removeprefix('stack.'): settings.pop(k) for k in list(settings) if k.startswith('stack.')}
        stack = None
        if stack_file is not None:
            stack = stacks.get(stack_file) or stacks.setdefault(stack_file, read_stack_params(stack_file))
        if stack_values:
            stack = dataclasses.replace(stack or TransducerParams(), **stack_values)
        config = RunConfig(scenario=part.scenario, stack=stack, **settings)
        config.node_overrides()  # the road class, the excitation, the profile files: checked as a run would
    except (ParameterError, InputFileError) as exc:
        where = study.source if part.name == 'main' else f'{study.source}: part {part.name}'
        msg = f'{where}: {here}: {exc}'
        raise ParameterError(msg) from None
    return config, files


def _file_digest(study: Study, path: Path, seen: dict[Path, str]) -> str:
    if path not in seen:
        try:
            seen[path] = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError as exc:
            msg = f'{study.source}: {path}: cannot read it ({exc.strerror or exc})'
            raise InputFileError(msg) from None
    return seen[path]


def identity_of(described: Mapping[str, Any]) -> dict[str, Any]:
    """What a study's stored rows belong to, from its description (`Study.describe` with its
    files, as JSON): all of it but the version and the grid's values, which ``--resume`` may
    extend (the summary takes the rows of the grid it is given)."""
    identity = {k: v for k, v in json_safe(dict(described)).items() if k != 'version'}
    identity['parts'] = [{**part, 'grid': list(part.get('grid', {}))} for part in identity.get('parts', [])]
    return identity


def file_digests(study: Study) -> dict[str, str]:
    """The files a study names (profiles, stack files) and a hash of each one's contents."""
    seen: dict[Path, str] = {}
    for part in study.parts:
        for axis in _FILE_AXES:
            for value in (part.fixed.get(axis), *part.grid.get(axis, ())):
                if value is not None:
                    _file_digest(study, (study.base_dir / value).resolve(), seen)
    return {str(path): digest for path, digest in seen.items()}


def _cell_key(part: str, sample: int | None, config: RunConfig, file_digests: list[str]) -> str:
    """A hash of what makes a cell and its result: its part and draw (two cells of one study
    may run the same configuration), its configuration, the files it reads, the version."""
    document = {
        'part': part,
        'sample': sample,
        'config': json_safe(config.to_dict()),
        'files': file_digests,
        'version': __version__,
    }
    return hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()[:32]
