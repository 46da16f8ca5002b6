"""Streaming time stepping of a linear plant closed by the PE stack's hysteretic port.

A `CoupledModel` describes a plant (the stack alone under a force, or the quarter car with
the stack in its strut) as an `FohSystem` whose last input is the hysteresis voltage
``v_h``; `StepSimulator` advances it frame by frame with carried state, so that frames of
any length give the same samples as one long call.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError
from .kernels import run_steps
from .linear import FohSystem, discretise_foh
from .params import HysteresisParams, TransducerParams

__all__ = [
    'ENERGY_FLOWS',
    'CoupledModel',
    'StepFrame',
    'StepSimulator',
    'checked_known',
    'compile_kernels',
    'concatenate_frames',
    'warm_up_kernels',
]

FloatArray = NDArray[np.float64]

#: The power flows integrated exactly over every step, in this order.
ENERGY_FLOWS: tuple[str, ...] = ('mechanical_net', 'electrical', 'damping')


@dataclass(frozen=True)
class CoupledModel:
    """A linear plant with FOH inputs ``[known..., v_h]`` and the stack's hysteretic port.

    ``output_rows[name]`` gives an output at a sample instant as a row over the augmented
    state ``[s, u, du]`` (outputs never depend on the slopes ``du``). ``energy_weights`` are
    the matrices ``M`` of the flows in `ENERGY_FLOWS` (``P = z^T M z``), ``charge_row`` the row
    of the terminal current ``i_p``. ``initial_state_map`` maps the first known input sample
    to the plant's equilibrium state.
    """

    system: FohSystem
    state_names: tuple[str, ...]
    known_names: tuple[str, ...]
    output_rows: dict[str, FloatArray]
    energy_weights: tuple[FloatArray, ...]
    charge_row: FloatArray
    initial_state_map: FloatArray
    transducer: TransducerParams
    conductance_s: float

    @property
    def hysteresis(self) -> HysteresisParams:
        return self.transducer.hysteresis

    def state_index(self, name: str) -> int:
        return self.state_names.index(name)


@dataclass
class StepFrame:
    """Consecutive samples produced by `StepSimulator.advance`.

    ``energy[:, m]`` is the exact integral of flow ``ENERGY_FLOWS[m]`` over the interval that
    ends at each sample [J] (0 for the very first sample of a run); ``dissipated`` is the
    hysteresis dissipation over that interval [J]; ``stored_energy`` the energy stored in the
    stack at each sample [J].
    """

    start_index: int
    states: FloatArray
    known: FloatArray
    hysteresis_voltage: FloatArray
    terminal_charge: FloatArray
    energy: FloatArray
    dissipated: FloatArray
    stored_energy: FloatArray
    model: CoupledModel = field(repr=False)

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def output(self, name: str) -> FloatArray:
        """The output ``name`` (see `CoupledModel.output_rows`) at every sample."""
        row = self.model.output_rows[name]
        ns = self.states.shape[1]
        nk = self.known.shape[1]
        value = self.states @ row[:ns] + self.known @ row[ns : ns + nk]
        return np.asarray(value + self.hysteresis_voltage * row[ns + nk], dtype=np.float64)

    def state(self, name: str) -> FloatArray:
        return np.asarray(self.states[:, self.model.state_index(name)])


class StepSimulator:
    """Advance a `CoupledModel` at a fixed sample period, frame after frame.

    Parameters
    ----------
    model : CoupledModel
        The plant.
    sample_period_s : float
        Period of the input and output samples [s].
    substeps : int
        Exact sub-steps per sample interval (the known inputs are interpolated linearly,
        ``v_h`` is solved at every sub-step).
    energies : bool
        Integrate the energy flows exactly (``False``: the frame's ``energy`` stays zero).
    """

    def __init__(self, model: CoupledModel, sample_period_s: float, substeps: int = 1, energies: bool = True) -> None:
        if not isinstance(substeps, int) or substeps < 1:
            msg = f'substeps must be a positive integer, got {substeps!r}'
            raise ParameterError(msg)
        if not np.isfinite(sample_period_s) or sample_period_s <= 0.0:
            msg = f'sample_period_s must be > 0, got {sample_period_s!r}'
            raise ParameterError(msg)
        self.model = model
        self.sample_period_s = float(sample_period_s)
        self.substeps = substeps
        weights = list(model.energy_weights) if energies else []  # predictions need no energy integrals
        disc = discretise_foh(model.system, self.sample_period_s / substeps, weights)
        self._transition = np.ascontiguousarray(disc.transition[: model.system.n_states])
        self._charge_row = np.ascontiguousarray(model.charge_row @ disc.integral)
        self._forms = disc.quadratic_forms
        hyst = model.hysteresis
        self._thresholds = np.array(hyst.thresholds_v, dtype=np.float64)
        self._slopes = np.array(hyst.slopes_f, dtype=np.float64)
        self._stored_diag = np.zeros(model.system.n_states)
        if 'internal_voltage' in model.state_names:  # a model of the stack itself
            p = model.transducer
            self._stored_diag[model.state_index('stack_compression')] = 0.5 * p.stiffness_n_per_m
            self._stored_diag[model.state_index('stack_velocity')] = 0.5 * p.mass_kg
            self._stored_diag[model.state_index('internal_voltage')] = 0.5 * p.capacitance_f
        self._state = np.zeros(model.system.n_states)
        self._hyst_state = np.zeros(2)
        self._play_state = np.zeros(hyst.n_operators)
        self._last_known: FloatArray | None = None
        self._next_index = 0

    @property
    def samples_done(self) -> int:
        return self._next_index

    def stored_energy(self) -> float:
        """Energy stored in the stack now [J]: kinetic, elastic, capacitor and hysteresis."""
        return float(self._stored_diag @ self._state**2 + 0.5 * np.sum(self._slopes * self._play_state**2))

    def advance(self, known: FloatArray) -> StepFrame:
        """Consume the known-input samples ``known`` (shape ``(n, n_known)``), return ``n`` samples."""
        known = checked_known(known, self.model.known_names, self._next_index)
        n = known.shape[0]
        ns = self.model.system.n_states
        nf = len(ENERGY_FLOWS)
        states = np.empty((n, ns))
        hyst = np.empty((n, 2))
        energy = np.zeros((n, nf))
        dissipated = np.zeros(n)
        stored = np.zeros(n)
        start = self._next_index
        first = 0
        if self._last_known is None and n > 0:
            self._state[:] = self.model.initial_state_map @ known[0]
            states[0] = self._state
            hyst[0] = self._hyst_state
            stored[0] = float(self._stored_diag @ self._state**2)
            self._last_known = known[0].copy()
            first = 1
        if n > first:
            assert self._last_known is not None
            ext = np.vstack([self._last_known[None, :], known[first:]])
            run_steps(
                self._transition,
                self._charge_row,
                self._forms,
                ext,
                self._state,
                self._hyst_state,
                self._play_state,
                self._thresholds,
                self._slopes,
                self.substeps,
                self.sample_period_s,
                self._play_state.size > 0,
                self._stored_diag,
                states[first:],
                hyst[first:],
                energy[first:],
                dissipated[first:],
                stored[first:],
            )
            self._last_known = known[-1].copy()
        self._next_index += n
        return StepFrame(
            start_index=start,
            states=states,
            known=known,
            hysteresis_voltage=hyst[:, 0].copy(),
            terminal_charge=hyst[:, 1].copy(),
            energy=energy,
            dissipated=dissipated,
            stored_energy=stored,
            model=self.model,
        )


def checked_known(known: FloatArray, names: tuple[str, ...], first_index: int) -> FloatArray:
    """``known`` as a C-contiguous ``(n, len(names))`` float array, finite; else `ParameterError`
    naming the columns or the first bad sample (counted from ``first_index``)."""
    known = np.ascontiguousarray(np.atleast_2d(np.asarray(known, dtype=np.float64)))
    if known.shape[1] != len(names):
        msg = f'expected {len(names)} known input column(s) {names}, got {known.shape[1]}'
        raise ParameterError(msg)
    if not np.all(np.isfinite(known)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(known), axis=1))[0]) + first_index
        msg = f'non-finite input {names} at sample {bad}'
        raise ParameterError(msg)
    return known


def warm_up_kernels() -> None:
    """Run the stepping kernel once now.

    The kernels compiled at install load in about a millisecond; numba's JIT (the fallback,
    `piezo_bench.core.kernels`) loads a cached kernel at its first call (~0.3 s of CPU). A
    node calls this at start-up so that neither stalls its first frame. Every model steps
    through the same kernel signature, so one small model serves all.
    """
    from .params import TransducerParams
    from .transducer import build_force_driven_model

    StepSimulator(build_force_driven_model(TransducerParams(), 1e-5), 1e-3).advance(np.zeros((3, 1)))


def compile_kernels() -> None:
    """Call every kernel the engines and the nodes use, with the types every later run does.

    Where the kernels were compiled at install (`piezo_bench.core.kernels`) this only loads
    them. Where numba's JIT serves (the checkout on ``sys.path``, an install built without
    numba.pycc) it compiles them into numba's cache at once, so that a user's first run
    compiles nothing (a test checks that no node or engine run adds a cache file after it):
    short runs of both engines, the UTM's step and sine and a road.
    """
    from .engine import simulate_road, simulate_road_split, simulate_utm
    from .kernels import filter_df2t
    from .params import CircuitParams
    from .utm import SineExcitation, StepExcitation

    simulate_road(duration_s=0.5)
    simulate_road_split(duration_s=0.5)
    simulate_utm(SineExcitation(1000.0, 2.0), 0.5)
    simulate_utm(StepExcitation(), 0.5)
    simulate_utm(SineExcitation(1000.0, 2.0), 0.5, circuit=CircuitParams(circuit='sece', dc_load='sensor'))
    filter_df2t(np.ones(4), np.ones(4), np.zeros(4), np.zeros(3))  # the long runs' filter
    warm_up_kernels()


def concatenate_frames(frames: list[StepFrame]) -> StepFrame:
    """Consecutive frames of one simulator as one frame."""
    return StepFrame(
        start_index=frames[0].start_index,
        states=np.concatenate([f.states for f in frames]),
        known=np.concatenate([f.known for f in frames]),
        hysteresis_voltage=np.concatenate([f.hysteresis_voltage for f in frames]),
        terminal_charge=np.concatenate([f.terminal_charge for f in frames]),
        energy=np.concatenate([f.energy for f in frames]),
        dissipated=np.concatenate([f.dissipated for f in frames]),
        stored_energy=np.concatenate([f.stored_energy for f in frames]),
        model=frames[0].model,
    )
