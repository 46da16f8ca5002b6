"""Identification of the stack's parameters from UTM measurements (paper section 4.3, eq. 17).

The model is driven with the measured force; its current and displacement are compared
with the measured ones by the paper's cost (eq. 17)::

    J = sum_runs int [ W_i (i - i_hat)^2 + W_x (x - x_hat)^2 ] dt,
    W_i = 1 / mean|i|,  W_x = 1 / mean|x|

minimised over log-parameters within bounds (a factor ``bound_factor`` around the
start) from several starts. The uncertainty comes from the Jacobian at the optimum.

What the data cannot determine is judged from the problem, not from a list, at the
optimum of each fit (a start far from the truth can look degenerate where the data are not):

- *Too weak*: a singular direction of the log-scaled Jacobian along which the noise
  spreads the estimate beyond 50 % (1 sigma). One parameter alone: it is undetermined
  (``b`` at 1-5 Hz, where ``b omega / k ~ 1e-4``). So is a parameter that runs to its bound.
- *Collinear*: the collinearity index of Brun, Reichert and Kuensch (2001, Water Resour.
  Res. 37(4), 1015-1030), ``gamma = 1 / sigma_min`` of the Jacobian with unit-norm
  columns, above ``COLLINEARITY_LIMIT``: the parameters of that direction are determined
  only in combination. With the current alone and ``C`` free, ``T``, ``C`` and the
  hysteresis capacitance form such a set (gamma ~ 700): in the quasi-static port the
  current sees ``T / (C + T^2 / k)`` and the series capacitance of ``C`` and the operators,
  and only the play operators' corners tell them apart.

Each such finding holds one parameter at its start (datasheet) value, preferring the
datasheet's own (``C``, ``k``) in a combination, then the rest are fitted again; the
check repeats until nothing is left. Values are never invented for what the data cannot see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError
from .params import HysteresisParams, TransducerParams
from .stepping import StepSimulator
from .transducer import build_force_driven_model

__all__ = ['FIT_GROUPS', 'IdentificationError', 'IdentificationResult', 'Measurement', 'identify', 'predict']

FloatArray = NDArray[np.float64]

#: What can be fitted; ``r`` and ``w`` stand for every operator's threshold and slope.
FIT_GROUPS = ('b', 'T', 'r', 'w', 'C', 'k')

#: Relative 1-sigma spread above which a parameter (or combination) counts as undetermined.
UNDETERMINED_SPREAD = 0.5
#: Collinearity index above which a set of parameters is determined only in combination
#: (Brun et al. 2001 call 10-15 critical; the paper's own set, b, T, r, w, stays near 5).
COLLINEARITY_LIMIT = 20.0
#: A parameter whose component in a weak direction exceeds this is part of that direction.
INVOLVED_COMPONENT = 0.2
#: What the paper took from the datasheet: held first when a combination must lose one.
DATASHEET_FIRST = ('C', 'k')


class IdentificationError(ParameterError):
    """The data cannot support a fit (no current, too short) or the fit did not converge."""


@dataclass(frozen=True)
class Measurement:
    """One UTM run as measured: force [N], stroke [m] and current [A] at uniform samples."""

    time_s: FloatArray
    force_n: FloatArray
    displacement_m: FloatArray
    current_a: FloatArray
    load_ohm: float
    name: str = 'run'

    def __post_init__(self) -> None:
        arrays = [
            np.asarray(a, dtype=np.float64) for a in (self.time_s, self.force_n, self.displacement_m, self.current_a)
        ]
        n = arrays[0].size
        if any(a.shape != (n,) for a in arrays):
            msg = f'{self.name}: time, force, displacement and current must be 1-D of equal length'
            raise IdentificationError(msg)
        if n < 200:
            msg = f'{self.name}: {n} samples are too few to identify anything (need >= 200)'
            raise IdentificationError(msg)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            msg = f'{self.name}: non-finite samples'
            raise IdentificationError(msg)
        steps = np.diff(arrays[0])
        if np.any(np.abs(steps - steps.mean()) > 0.01 * steps.mean()):
            msg = f'{self.name}: not uniformly sampled'
            raise IdentificationError(msg)
        if not np.any(arrays[3] != 0.0):
            msg = f'{self.name}: the current channel is all zero; eq. 17 needs a measured current'
            raise IdentificationError(msg)
        if not (math.isfinite(self.load_ohm) and self.load_ohm > 0.0):
            msg = f'{self.name}: load_ohm must be > 0, got {self.load_ohm!r}'
            raise IdentificationError(msg)
        for field, value in zip(('time_s', 'force_n', 'displacement_m', 'current_a'), arrays, strict=True):
            object.__setattr__(self, field, value)

    @property
    def sample_period_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])


def _names(fit: tuple[str, ...], n_operators: int) -> list[str]:
    names: list[str] = []
    for group in fit:
        if group in ('r', 'w'):
            names += [f'{group}_{j + 1}' for j in range(n_operators)]
        else:
            names.append(group)
    return names


def _get(params: TransducerParams, name: str) -> float:
    if name.startswith('r_'):
        return params.hysteresis.thresholds_v[int(name[2:]) - 1]
    if name.startswith('w_'):
        return params.hysteresis.slopes_f[int(name[2:]) - 1]
    field = {'b': 'damping_n_s_per_m', 'T': 'coupling_n_per_v', 'C': 'capacitance_f', 'k': 'stiffness_n_per_m'}[name]
    return float(getattr(params, field))


def _with(params: TransducerParams, values: dict[str, float]) -> TransducerParams:
    r = list(params.hysteresis.thresholds_v)
    w = list(params.hysteresis.slopes_f)
    scalars = {}
    for name, value in values.items():
        if name.startswith('r_'):
            r[int(name[2:]) - 1] = value
        elif name.startswith('w_'):
            w[int(name[2:]) - 1] = value
        else:
            field = {'b': 'damping_n_s_per_m', 'T': 'coupling_n_per_v', 'C': 'capacitance_f', 'k': 'stiffness_n_per_m'}
            scalars[field[name]] = value
    return replace(params, hysteresis=HysteresisParams(tuple(r), tuple(w)), **scalars)


def predict(params: TransducerParams, run: Measurement) -> tuple[FloatArray, FloatArray]:
    """Model displacement [m] and current [A] for the measured force of ``run``."""
    model = build_force_driven_model(params, 1.0 / run.load_ohm)
    frame = StepSimulator(model, run.sample_period_s, energies=False).advance(run.force_n[:, None])
    return frame.output('displacement'), frame.output('current')


def _residuals(params: TransducerParams, runs: list[Measurement], use_displacement: bool = True) -> FloatArray:
    parts = []
    for run in runs:
        x_hat, i_hat = predict(params, run)
        h = run.sample_period_s
        w_i = 1.0 / float(np.mean(np.abs(run.current_a)))
        parts.append(math.sqrt(w_i * h) * (run.current_a - i_hat))  # eq. 17, current term
        if use_displacement:
            w_x = 1.0 / float(np.mean(np.abs(run.displacement_m)))
            parts.append(math.sqrt(w_x * h) * (run.displacement_m - x_hat))  # eq. 17, displacement term
    return np.concatenate(parts)


@dataclass(frozen=True)
class IdentificationResult:
    """Fitted parameters with 1-sigma uncertainties, the eq. 17 cost, and what is undetermined.

    ``undetermined`` are the parameters held at their start values (alone or as the held
    member of a combination); ``combinations`` the sets determined only together;
    ``collinearity`` the largest collinearity index of the parameters finally fitted.
    """

    params: TransducerParams
    names: tuple[str, ...]
    values: tuple[float, ...]
    relative_std: tuple[float, ...]
    cost: float
    undetermined: tuple[str, ...]
    combinations: tuple[tuple[str, ...], ...]
    collinearity: float
    evaluations: int

    def std(self, name: str) -> float:
        index = self.names.index(name)
        return self.values[index] * self.relative_std[index]


def identify(
    runs: list[Measurement],
    fit: tuple[str, ...] = ('b', 'T', 'r', 'w'),
    n_operators: int = 3,
    start: TransducerParams | None = None,
    starts: int = 3,
    bound_factor: float = 20.0,
    seed: int = 0,
    use_displacement: bool = True,
) -> IdentificationResult:
    """Fit ``fit`` (groups of `FIT_GROUPS`) to ``runs`` by eq. 17; see the module docstring.

    ``use_displacement=False`` keeps only the current term of the cost.
    """
    import scipy.optimize

    if not runs:
        msg = 'no runs to identify from'
        raise IdentificationError(msg)
    unknown = [g for g in fit if g not in FIT_GROUPS]
    if unknown:
        msg = f'cannot fit {", ".join(unknown)}: choose from {", ".join(FIT_GROUPS)}'
        raise IdentificationError(msg)
    if not isinstance(n_operators, int) or not 1 <= n_operators <= 10:
        msg = f'n_operators must be an integer in [1, 10], got {n_operators!r}'
        raise IdentificationError(msg)
    base = start or TransducerParams()
    if base.hysteresis.n_operators != n_operators:
        spread = np.geomspace(0.1, 0.6, n_operators)
        total = sum(base.hysteresis.slopes_f) or 4.3e-6
        base = replace(base, hysteresis=HysteresisParams(tuple(spread), tuple([total / n_operators] * n_operators)))
    names = _names(fit, n_operators)
    theta0 = np.log([_get(base, name) for name in names])
    lower, upper = theta0 - math.log(bound_factor), theta0 + math.log(bound_factor)
    evaluations = [0]

    def residuals(theta: FloatArray) -> FloatArray:
        evaluations[0] += 1
        values = dict(zip(names, np.exp(theta), strict=True))
        try:
            return _residuals(_with(base, values), runs, use_displacement)
        except ParameterError:  # a trial outside the physical range: a large, finite penalty
            return np.full(sum((2 if use_displacement else 1) * r.time_s.size for r in runs), 1e3)

    def jacobian(theta: FloatArray, columns: list[int]) -> FloatArray:
        step = 1e-3
        unit = np.eye(theta.size)
        return np.column_stack(
            [(residuals(theta + step * unit[j]) - residuals(theta - step * unit[j])) / (2 * step) for j in columns]
        )

    def solve(free: list[int], fixed_theta: FloatArray) -> object:
        def partial(sub_theta: FloatArray) -> FloatArray:
            theta = fixed_theta.copy()
            theta[free] = sub_theta
            return residuals(theta)

        rng = np.random.default_rng(seed)
        best_fit = None
        for attempt in range(max(1, starts)):
            guess = fixed_theta[free]
            if attempt:
                guess = np.clip(guess + rng.normal(0.0, 0.5, guess.size), lower[free], upper[free])
            result = scipy.optimize.least_squares(
                partial, guess, bounds=(lower[free], upper[free]), diff_step=1e-3, max_nfev=200 * guess.size
            )
            if best_fit is None or result.cost < best_fit.cost:
                best_fit = result
        return best_fit

    all_free = list(range(len(names)))
    first = solve(all_free, theta0.copy())
    assert first is not None
    if not first.success:  # type: ignore[attr-defined]
        msg = f'the fit did not converge: {first.message}'  # type: ignore[attr-defined]
        raise IdentificationError(msg)
    theta = first.x  # type: ignore[attr-defined]
    held: list[int] = []
    combinations: list[tuple[str, ...]] = []
    while True:
        free = [j for j in all_free if j not in held]
        cost = float(np.sum(residuals(theta) ** 2))
        jac = jacobian(theta, free)  # judged where the fit ended; also the uncertainty's, at the last
        found = _weak_directions(jac, cost)
        to_hold = [
            free[j]
            for j in range(len(free))
            if min(theta[free[j]] - lower[free[j]], upper[free[j]] - theta[free[j]]) < 0.01
        ]
        for members in found:
            group = [free[j] for j in members]
            if len(group) > 1:
                combo = tuple(names[j] for j in group)
                if combo not in combinations:
                    combinations.append(combo)
            if not any(j in to_hold for j in group):
                to_hold.append(_member_to_hold(group, names))
        if not to_hold or len(held) + len(set(to_hold)) >= len(names):
            break
        held = sorted(set(held) | set(to_hold))
        theta = theta.copy()
        theta[held] = theta0[held]  # the datasheet values stand where the data say nothing
        refit = solve([j for j in all_free if j not in held], theta)
        assert refit is not None
        theta[[j for j in all_free if j not in held]] = refit.x  # type: ignore[attr-defined]
    theta_final = theta
    undetermined = [names[j] for j in held]
    dof = max(1, jac.shape[0] - len(free))
    sigma2 = cost / dof
    relative_std = np.full(len(names), math.inf)
    with np.errstate(divide='ignore'):
        covariance = np.linalg.pinv(jac.T @ jac, rcond=1e-15)
    relative_std[free] = np.sqrt(np.maximum(np.diag(covariance), 0.0) * sigma2)
    collinearity = _collinearity_index(jac) if free else math.inf
    values = np.exp(theta_final)
    values[held] = [_get(base, names[j]) for j in held]  # exactly the start values, not exp(log(.))
    return IdentificationResult(
        params=_with(base, dict(zip(names, values, strict=True))),
        names=tuple(names),
        values=tuple(float(v) for v in values),
        relative_std=tuple(float(x) for x in relative_std),
        cost=cost,
        undetermined=tuple(undetermined),
        combinations=tuple(combinations),
        collinearity=collinearity,
        evaluations=evaluations[0],
    )


def _collinearity_index(jac: FloatArray) -> float:
    """Brun et al.'s gamma: 1 / sigma_min of the Jacobian with unit-norm columns."""
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0.0):
        return math.inf
    smallest = float(np.linalg.svd(jac / norms, compute_uv=False)[-1])
    return 1.0 / smallest if smallest > 0.0 else math.inf


def _weak_directions(jac: FloatArray, cost: float) -> list[list[int]]:
    """Column sets of the directions the data cannot fix: too weak for the noise, or collinear.

    Overlapping sets are merged; each set lists its columns largest component first.
    """
    found: list[list[int]] = []
    dof = max(1, jac.shape[0] - jac.shape[1])
    noise = math.sqrt(cost / dof)
    _, singular, vt = np.linalg.svd(jac, full_matrices=False)  # log-parameters: spreads are relative
    for value, vector in zip(singular, vt, strict=True):
        if value <= 0.0 or noise / value > UNDETERMINED_SPREAD:
            found.append(_involved(vector))
    norms = np.linalg.norm(jac, axis=0)
    if np.all(norms > 0.0):
        _, singular, vt = np.linalg.svd(jac / norms, full_matrices=False)
        for value, vector in zip(singular, vt, strict=True):
            if value <= 0.0 or 1.0 / value > COLLINEARITY_LIMIT:
                found.append(_involved(vector))
    merged: list[list[int]] = []  # overlapping sets are one degeneracy seen twice: merge them
    for members in filter(None, found):
        overlapping = [group for group in merged if set(group) & set(members)]
        union = [j for group in overlapping for j in group]
        union += [j for j in members if j not in union]
        merged = [group for group in merged if group not in overlapping] + [union]
    return merged


def _involved(vector: FloatArray) -> list[int]:
    """The columns a direction moves, largest component first."""
    order = np.argsort(-np.abs(vector), kind='stable')
    return [int(j) for j in order if abs(vector[j]) > INVOLVED_COMPONENT]


def _member_to_hold(group: list[int], names: list[str]) -> int:
    """Which member of a set the data cannot split is held: a datasheet value, else the largest."""
    members = [names[j] for j in group]
    for preferred in DATASHEET_FIRST:
        if preferred in members:
            return group[members.index(preferred)]
    return group[0]
