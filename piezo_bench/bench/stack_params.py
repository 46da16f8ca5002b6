"""The stack's parameters as a ``transducer`` node parameters file: written by `identify`,
read by ``run --stack-params`` (both engines), loaded by the node with ``--params-file``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ..core.errors import ParameterError
from ..core.params import HysteresisParams, TransducerParams
from ..csvio import InputFileError

__all__ = ['read_stack_params', 'read_yaml', 'stack_from_dict', 'stack_overrides', 'transducer_params_yaml']

_SCALARS = ('mass_kg', 'damping_n_s_per_m', 'stiffness_n_per_m', 'capacitance_f', 'coupling_n_per_v')
_HYSTERESIS = ('enabled', 'thresholds_v', 'slopes_f')


def transducer_params_yaml(params: TransducerParams) -> str:
    """The transducer node's parameters file for ``params`` (floats exact: PyYAML writes their repr)."""
    hyst = params.hysteresis
    stack: dict[str, Any] = {name: float(getattr(params, name)) for name in _SCALARS}
    stack['hysteresis'] = {
        'enabled': bool(hyst.n_operators),
        'thresholds_v': [float(v) for v in hyst.thresholds_v],
        'slopes_f': [float(v) for v in hyst.slopes_f],
    }
    document = {'transducer': {'ros__parameters': {'stack': stack}}}
    return yaml.safe_dump(document, sort_keys=False, default_flow_style=None)


def read_yaml(path: Path, what: str) -> Any:
    """The YAML document in ``path``; a one-line `InputFileError` if it cannot be read or parsed."""
    try:
        return yaml.safe_load(path.read_text(encoding='utf-8'))
    except OSError as exc:
        msg = f'{path}: cannot read the {what} ({exc.strerror or exc})'
        raise InputFileError(msg) from None
    except yaml.YAMLError as exc:
        msg = f'{path}: not YAML ({str(exc).splitlines()[0]})'
        raise InputFileError(msg) from None


def read_stack_params(path: str | Path) -> TransducerParams:
    """The stack of a transducer parameters file; a one-line `InputFileError` names what is wrong."""
    path = Path(path)
    document = read_yaml(path, 'stack parameters')
    try:
        stack = document['transducer']['ros__parameters']['stack']
    except (KeyError, TypeError):
        msg = f'{path}: no transducer: ros__parameters: stack: section (as identify --out writes it)'
        raise InputFileError(msg) from None
    if not isinstance(stack, dict):
        msg = f'{path}: transducer.ros__parameters.stack must be a mapping'
        raise InputFileError(msg)
    hysteresis = stack.get('hysteresis', {})
    unknown = [k for k in stack if k not in (*_SCALARS, 'hysteresis')]
    unknown += [f'hysteresis.{k}' for k in (hysteresis if isinstance(hysteresis, dict) else {}) if k not in _HYSTERESIS]
    if unknown or not isinstance(hysteresis, dict):
        what = ', '.join(f'stack.{k}' for k in unknown) or 'stack.hysteresis (not a mapping)'
        msg = f'{path}: unknown stack parameter(s) {what}'
        raise InputFileError(msg)
    try:
        return stack_from_dict(stack)
    except (TypeError, ValueError) as exc:  # ParameterError is a ValueError and names the field
        prefix = '' if isinstance(exc, ParameterError) else 'a malformed value: '
        msg = f'{path}: {prefix}{exc}'
        raise InputFileError(msg) from None


def stack_overrides(params: TransducerParams) -> dict[str, Any]:
    """``-p`` overrides that give the transducer node ``params``."""
    hyst = params.hysteresis
    out: dict[str, Any] = {f'stack.{name}': float(getattr(params, name)) for name in _SCALARS}
    out['stack.hysteresis.enabled'] = bool(hyst.n_operators)
    if hyst.n_operators:
        out['stack.hysteresis.thresholds_v'] = [float(v) for v in hyst.thresholds_v]
        out['stack.hysteresis.slopes_f'] = [float(v) for v in hyst.slopes_f]
    return out


def _number(value: Any, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        msg = f'{name} must be a number, got {value!r}'
        raise ParameterError(msg) from None


def _numbers(values: Any, name: str) -> tuple[float, ...]:
    if not isinstance(values, (list, tuple)):
        msg = f'{name} must be a list of numbers, got {values!r}'
        raise ParameterError(msg)
    return tuple(_number(v, name) for v in values)


def stack_from_dict(stack: dict[str, Any]) -> TransducerParams:
    """`TransducerParams` from the ``stack`` mapping of a parameters file, or from its
    ``dataclasses.asdict`` form (a run's stored configuration); a missing key keeps Table 5."""
    defaults = TransducerParams()
    hysteresis = stack.get('hysteresis', {})
    values: dict[str, Any] = {
        name: _number(stack.get(name, getattr(defaults, name)), f'stack.{name}') for name in _SCALARS
    }
    if hysteresis.get('enabled', True):
        thresholds = hysteresis.get('thresholds_v', defaults.hysteresis.thresholds_v)
        slopes = hysteresis.get('slopes_f', defaults.hysteresis.slopes_f)
        values['hysteresis'] = HysteresisParams(
            _numbers(thresholds, 'stack.hysteresis.thresholds_v'), _numbers(slopes, 'stack.hysteresis.slopes_f')
        )
    else:
        values['hysteresis'] = HysteresisParams.disabled()
    return TransducerParams(**values)
