"""Quarter car with the PE stack between the unsprung mass and the strut (paper section 5).

MODEL.md section 6 (paper eq. 18-19, with ``x1 + x1`` read as ``x1 + x``)::

    F       = k2 (x1 - x - x2) + b2 (x1' - x' - x2')      strut force = force on the stack
    m2 x2'' = F
    m1 x1'' = k1 (x0 - x1) + b1 (x0' - x1') - F_tr        F_tr = k x + b x' + T v_t

The road ``x0`` is piecewise linear between samples, so ``x0'`` is the slope of each interval:
height and rate are consistent by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .linear import FohSystem
from .params import HysteresisParams, QuarterCarParams, TransducerParams
from .stepping import CoupledModel, StepSimulator
from .transducer import stack_energy_weights

__all__ = [
    'PlantFrame',
    'QuarterCarPlant',
    'build_rigid_plant_model',
    'build_road_model',
    'rigid_stack_transfer',
]

FloatArray = NDArray[np.float64]


def _unit(n: int, i: int) -> FloatArray:
    e = np.zeros(n)
    e[i] = 1.0
    return e


def build_road_model(car: QuarterCarParams, stack: TransducerParams, conductance_s: float) -> CoupledModel:
    """Quarter car and stack coupled tightly: states ``[x1, x1', x2, x2', x, x', v_t]``.

    Known input: the road height ``x0`` [m].
    """
    m1, m2 = car.unsprung_mass_kg, car.sprung_mass_kg
    k1, k2 = car.tyre_stiffness_n_per_m, car.spring_stiffness_n_per_m
    b1, b2 = car.tyre_damping_n_s_per_m, car.strut_damping_n_s_per_m
    m, b, k = stack.mass_kg, stack.damping_n_s_per_m, stack.stiffness_n_per_m
    c, t, g = stack.capacitance_f, stack.coupling_n_per_v, conductance_s
    ns = 7
    strut = np.array([k2, b2, -k2, -b2, -k2, -b2, 0.0])  # F (eq. 19)
    passed_on = np.array([0.0, 0.0, 0.0, 0.0, k, b, t])  # F_tr = k x + b x' + T v_t
    a = np.zeros((ns, ns))
    a[0, 1] = 1.0
    a[1] = (-passed_on + np.array([-k1, -b1, 0, 0, 0, 0, 0])) / m1  # eq. 18
    a[2, 3] = 1.0
    a[3] = strut / m2  # eq. 19
    a[4, 5] = 1.0
    a[5] = (strut - passed_on) / m  # eq. 3 with the strut force as F
    a[6, 5] = t / c
    a[6, 6] = -g / c
    b_in = np.zeros((ns, 2))  # inputs [x0, v_h]
    b_in[1, 0] = k1 / m1
    b_in[6, 1] = g / c
    b_rate = np.zeros((ns, 2))
    b_rate[1, 0] = b1 / m1  # b1 x0'
    system = FohSystem(a=a, b=b_in, b_rate=b_rate)
    nz = system.n_augmented  # [s(7), x0, v_h, dx0, dv_h]
    force = np.concatenate([strut, np.zeros(nz - ns)])
    velocity = _unit(nz, 5)
    voltage = _unit(nz, 6) - _unit(nz, 8)
    init = np.zeros((ns, 1))
    init[0, 0] = init[2, 0] = 1.0  # at rest on the road's first height
    return CoupledModel(
        system=system,
        state_names=(
            'unsprung_displacement',
            'unsprung_velocity',
            'sprung_displacement',
            'sprung_velocity',
            'stack_compression',
            'stack_velocity',
            'internal_voltage',
        ),
        known_names=('road_height',),
        output_rows={
            'road_height': _unit(nz, 7),
            'force': force,
            'displacement': _unit(nz, 4),
            'velocity': velocity,
            'voltage': voltage,
            'current': g * voltage,
            'transduced_force': t * _unit(nz, 6),
        },
        energy_weights=stack_energy_weights(stack, g, force, velocity, voltage),
        charge_row=g * voltage,
        initial_state_map=init,
        transducer=stack,
        conductance_s=g,
    )


def build_rigid_plant_model(car: QuarterCarParams) -> CoupledModel:
    """The quarter car alone, the stack compression a known input: states ``[x1, x1', x2, x2']``.

    Known inputs: road height ``x0`` and stack compression ``x`` [m], both piecewise linear.
    The stack passes on the strut force (``F_tr = F - m x''``, the 16 g stack's inertia
    neglected: about 1e-9 of ``F`` on a road).
    """
    m1, m2 = car.unsprung_mass_kg, car.sprung_mass_kg
    k1, k2 = car.tyre_stiffness_n_per_m, car.spring_stiffness_n_per_m
    b1, b2 = car.tyre_damping_n_s_per_m, car.strut_damping_n_s_per_m
    ns = 4
    strut_states = np.array([k2, b2, -k2, -b2])
    a = np.zeros((ns, ns))
    a[0, 1] = 1.0
    a[1] = (np.array([-k1, -b1, 0.0, 0.0]) - strut_states) / m1
    a[2, 3] = 1.0
    a[3] = strut_states / m2
    b_in = np.zeros((ns, 3))  # inputs [x0, x, v_h (unused)]
    b_in[1, 0] = k1 / m1
    b_in[1, 1] = k2 / m1
    b_in[3, 1] = -k2 / m2
    b_rate = np.zeros((ns, 3))
    b_rate[1, 0] = b1 / m1
    b_rate[1, 1] = b2 / m1
    b_rate[3, 1] = -b2 / m2
    system = FohSystem(a=a, b=b_in, b_rate=b_rate)
    nz = system.n_augmented
    # strut force at a sample without the b2 x' term (added with the sampled stack velocity)
    spring_part = np.concatenate([strut_states, [0.0, -k2, 0.0], np.zeros(3)])
    init = np.zeros((ns, 2))
    init[0, 0] = init[2, 0] = 1.0
    return CoupledModel(
        system=system,
        state_names=('unsprung_displacement', 'unsprung_velocity', 'sprung_displacement', 'sprung_velocity'),
        known_names=('road_height', 'stack_compression'),
        output_rows={'strut_force_without_stack_rate': spring_part},
        energy_weights=(),
        charge_row=np.zeros(nz),
        initial_state_map=init,
        transducer=TransducerParams(hysteresis=HysteresisParams.disabled()),
        conductance_s=0.0,
    )


@dataclass
class PlantFrame:
    """Samples of the quarter-car plant: strut force [N] and the car's states [m, m/s]."""

    force: FloatArray
    unsprung_displacement: FloatArray
    sprung_displacement: FloatArray
    unsprung_velocity: FloatArray
    sprung_velocity: FloatArray


class QuarterCarPlant:
    """The quarter car for a split bench: road and stack motion in, strut force out.

    The stack's compression and velocity are inputs (in the node bench: those of the
    previous frame, one frame late; the error is of order ``k2 / k`` ~ 2e-4 of the force).
    """

    def __init__(self, car: QuarterCarParams, sample_period_s: float, substeps: int = 1) -> None:
        self.car = car
        self._sim = StepSimulator(build_rigid_plant_model(car), sample_period_s, substeps)

    def advance(self, road_height: FloatArray, stack_compression: FloatArray, stack_velocity: FloatArray) -> PlantFrame:
        """Advance over the samples of ``road_height`` with the given stack motion."""
        known = np.column_stack([road_height, stack_compression])
        frame = self._sim.advance(known)
        force = frame.output('strut_force_without_stack_rate') - (
            self.car.strut_damping_n_s_per_m * np.asarray(stack_velocity, dtype=np.float64)
        )
        return PlantFrame(
            force=force,
            unsprung_displacement=frame.state('unsprung_displacement'),
            sprung_displacement=frame.state('sprung_displacement'),
            unsprung_velocity=frame.state('unsprung_velocity'),
            sprung_velocity=frame.state('sprung_velocity'),
        )


def rigid_stack_transfer(car: QuarterCarParams, frequency_hz: FloatArray) -> FloatArray:
    """Analytic road-to-sprung-mass response ``X2 / X0`` of the 2-DOF car with a rigid stack."""
    s = 2j * np.pi * np.asarray(frequency_hz, dtype=np.float64)
    tyre = car.tyre_stiffness_n_per_m + car.tyre_damping_n_s_per_m * s
    strut = car.spring_stiffness_n_per_m + car.strut_damping_n_s_per_m * s
    # m2 s^2 X2 = strut (X1 - X2)  ->  X1 = X2 (m2 s^2 + strut) / strut
    # m1 s^2 X1 = tyre (X0 - X1) - strut (X1 - X2)
    ratio_x1_x2 = (car.sprung_mass_kg * s**2 + strut) / strut
    denominator = (car.unsprung_mass_kg * s**2 + tyre + strut) * ratio_x1_x2 - strut
    return np.asarray(tyre / denominator)
