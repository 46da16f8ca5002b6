"""The PE stack as a two-port (LPEM, paper section 2; MODEL.md section 1).

Mechanical port (eq. 3, 7)::

    m x'' + b x' + k x = F - T v_t

Electrical side (eq. 4-6, 9, with MODEL.md's signs)::

    C v_t' = T x' - i_p,    v_p = v_t - v_h,    q_p = int i_p dt = sum_j w_j P_{r_j}[v_h]

closed by a load with the port law ``i_p = G v_p`` (eq. 10-11 and MODEL.md section 2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .linear import FohSystem
from .params import TransducerParams
from .stepping import CoupledModel

__all__ = ['build_force_driven_model', 'stack_energy_weights']

FloatArray = NDArray[np.float64]


def _unit(n: int, i: int) -> FloatArray:
    e = np.zeros(n)
    e[i] = 1.0
    return e


def _symmetric_product(a: FloatArray, b: FloatArray) -> FloatArray:
    """``M`` with ``z^T M z = (a . z)(b . z)``."""
    return 0.5 * (np.outer(a, b) + np.outer(b, a))


def stack_energy_weights(
    params: TransducerParams,
    conductance_s: float,
    force_row: FloatArray,
    velocity_row: FloatArray,
    voltage_row: FloatArray,
) -> tuple[FloatArray, ...]:
    """Weights of ``P_mec = F x'`` (eq. 14), ``P_ele = G v_p^2`` and ``P_damp = b x'^2``."""
    return (
        _symmetric_product(force_row, velocity_row),
        conductance_s * np.outer(voltage_row, voltage_row),
        params.damping_n_s_per_m * np.outer(velocity_row, velocity_row),
    )


def build_force_driven_model(
    params: TransducerParams,
    conductance_s: float,
    source_stiffness_n_per_m: float = 0.0,
    source_damping_n_s_per_m: float = 0.0,
) -> CoupledModel:
    """The stack loaded by a prescribed force (the UTM), leads closed by ``i_p = G v_p``.

    States ``[x, x', v_t]``; known input: the force ``F`` [N]. With a source stiffness
    ``k_s`` and damping ``b_s`` the input is instead a source's *blocked force* ``F_b`` (the
    force it would exert on a stack held at ``x = 0``), and the force on the stack is
    ``F = F_b - k_s x - b_s x'``: a strut in series with the stack (`build_strut_driven_model`).
    """
    m = params.mass_kg
    b = params.damping_n_s_per_m + source_damping_n_s_per_m
    k = params.stiffness_n_per_m + source_stiffness_n_per_m
    c = params.capacitance_f
    t = params.coupling_n_per_v
    g = conductance_s
    a = np.array(
        [
            [0.0, 1.0, 0.0],
            [-k / m, -b / m, -t / m],  # eq. 3 with F_t = T v_t (eq. 7)
            [0.0, t / c, -g / c],  # C v_t' = T x' - G (v_t - v_h)   (eq. 4-6, 9)
        ]
    )
    b_in = np.array([[0.0, 0.0], [1.0 / m, 0.0], [0.0, g / c]])
    system = FohSystem(a=a, b=b_in, b_rate=np.zeros((3, 2)))
    nz = system.n_augmented  # [x, x', v_t, F, v_h, dF, dv_h]
    force = _unit(nz, 3) - source_stiffness_n_per_m * _unit(nz, 0) - source_damping_n_s_per_m * _unit(nz, 1)
    velocity = _unit(nz, 1)
    voltage = _unit(nz, 2) - _unit(nz, 4)
    return CoupledModel(
        system=system,
        state_names=('stack_compression', 'stack_velocity', 'internal_voltage'),
        known_names=('force',),
        output_rows={
            'force': force,
            'displacement': _unit(nz, 0),
            'velocity': velocity,
            'voltage': voltage,
            'current': g * voltage,
            'transduced_force': t * _unit(nz, 2),
        },
        energy_weights=stack_energy_weights(params, g, force, velocity, voltage),
        charge_row=g * voltage,
        initial_state_map=np.array([[1.0 / k], [0.0], [0.0]]),  # static preload, discharged
        transducer=params,
        conductance_s=g,
    )
