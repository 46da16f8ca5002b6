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
from .transducer import build_force_driven_model, stack_energy_weights

__all__ = [
    'PlantFrame',
    'QuarterCarPlant',
    'StackLaw',
    'StrutLaw',
    'build_rigid_plant_model',
    'build_road_model',
    'build_strut_driven_model',
    'residual_force',
    'rigid_stack_transfer',
]

FloatArray = NDArray[np.float64]

#: The car's states ``[x1, x1', x2, x2']`` and the stack's ``[x, x']``, in every model's order.
_CAR_STATES = ('unsprung_displacement', 'unsprung_velocity', 'sprung_displacement', 'sprung_velocity')
_STACK_STATES = ('stack_compression', 'stack_velocity')


def _unit(n: int, i: int) -> FloatArray:
    e = np.zeros(n)
    e[i] = 1.0
    return e


def _car_rows(car: QuarterCarParams, strut: FloatArray, passed_on: FloatArray) -> FloatArray:
    """``A`` with the car's rows filled, for states that start ``[x1, x1', x2, x2']``.

    ``strut`` is the row of the strut force ``F`` on the sprung mass (eq. 19), ``passed_on``
    the row of the force the stack passes on to the unsprung mass (eq. 18).
    """
    ns = strut.size
    tyre = np.zeros(ns)
    tyre[0], tyre[1] = -car.tyre_stiffness_n_per_m, -car.tyre_damping_n_s_per_m
    a = np.zeros((ns, ns))
    a[0, 1] = 1.0
    a[1] = (tyre - passed_on) / car.unsprung_mass_kg  # eq. 18
    a[2, 3] = 1.0
    a[3] = strut / car.sprung_mass_kg  # eq. 19
    return a


def _road_inputs(car: QuarterCarParams, ns: int, n_inputs: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``B``, ``B_d`` with the road ``x0`` as input 0 (the tyre's k1 x0 + b1 x0'), and the initial
    state map that starts the car at rest on the road's first height."""
    m1 = car.unsprung_mass_kg
    b_in = np.zeros((ns, n_inputs))
    b_in[1, 0] = car.tyre_stiffness_n_per_m / m1
    b_rate = np.zeros((ns, n_inputs))
    b_rate[1, 0] = car.tyre_damping_n_s_per_m / m1
    init = np.zeros((ns, n_inputs - 1))
    init[0, 0] = init[2, 0] = 1.0
    return b_in, b_rate, init


def build_road_model(car: QuarterCarParams, stack: TransducerParams, conductance_s: float) -> CoupledModel:
    """Quarter car and stack coupled tightly: states ``[x1, x1', x2, x2', x, x', v_t]``.

    Known input: the road height ``x0`` [m].
    """
    k2, b2 = car.spring_stiffness_n_per_m, car.strut_damping_n_s_per_m
    m, b, k = stack.mass_kg, stack.damping_n_s_per_m, stack.stiffness_n_per_m
    c, t, g = stack.capacitance_f, stack.coupling_n_per_v, conductance_s
    ns = 7
    strut = np.array([k2, b2, -k2, -b2, -k2, -b2, 0.0])  # F (eq. 19)
    passed_on = np.array([0.0, 0.0, 0.0, 0.0, k, b, t])  # F_tr = k x + b x' + T v_t
    a = _car_rows(car, strut, passed_on)
    a[4, 5] = 1.0
    a[5] = (strut - passed_on) / m  # eq. 3 with the strut force as F
    a[6, 5] = t / c
    a[6, 6] = -g / c
    b_in, b_rate, init = _road_inputs(car, ns, 2)  # inputs [x0, v_h]
    b_in[6, 1] = g / c
    system = FohSystem(a=a, b=b_in, b_rate=b_rate)
    nz = system.n_augmented  # [s(7), x0, v_h, dx0, dv_h]
    force = np.concatenate([strut, np.zeros(nz - ns)])
    velocity = _unit(nz, 5)
    voltage = _unit(nz, 6) - _unit(nz, 8)
    return CoupledModel(
        system=system,
        state_names=(*_CAR_STATES, *_STACK_STATES, 'internal_voltage'),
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


@dataclass(frozen=True)
class StackLaw:
    """The stack's mechanical port as its neighbours see it (announced by the transducer).

    ``F = m x'' + b x' + k_oc x + f_r``: mass, damping and open-circuit stiffness, with the
    residual force ``f_r = T v_t - (T^2 / C) x`` (charge that has left through the leads)
    sent separately, frame by frame.
    """

    mass_kg: float
    damping_n_s_per_m: float
    stiffness_n_per_m: float

    @classmethod
    def of(cls, stack: TransducerParams) -> StackLaw:
        return cls(stack.mass_kg, stack.damping_n_s_per_m, stack.open_circuit_stiffness_n_per_m)


@dataclass(frozen=True)
class StrutLaw:
    """The strut's side of the stack's mechanical port (announced by the quarter car).

    Spring ``k2`` and damper ``b2`` in series with the stack: the strut force is
    ``F = F_b - k2 x - b2 x'``, with the *blocked force* ``F_b = k2 (x1 - x2) + b2 (x1' - x2')``
    (the force on a stack held at ``x = 0``) sent frame by frame. Fast changes of the
    stack's stroke (an inductor ring, a bridge closing) reach ``F`` at once through
    ``b2 x'``; only the masses, which move slowly, see them a frame late.
    """

    stiffness_n_per_m: float
    damping_n_s_per_m: float

    @classmethod
    def of(cls, car: QuarterCarParams) -> StrutLaw:
        return cls(car.spring_stiffness_n_per_m, car.strut_damping_n_s_per_m)


def build_strut_driven_model(stack: TransducerParams, conductance_s: float, strut: StrutLaw) -> CoupledModel:
    """The stack in the strut, driven by the strut's blocked force ``F_b`` [N] (its known input).

    States ``[x, x', v_t]``; output ``force`` is the strut force on the stack (eq. 19).
    """
    return build_force_driven_model(stack, conductance_s, strut.stiffness_n_per_m, strut.damping_n_s_per_m)


def residual_force(stack: TransducerParams, displacement: FloatArray, internal_voltage: FloatArray) -> FloatArray:
    """``f_r = T v_t - (T^2 / C) x``: the stack's force beyond its open-circuit law [N]."""
    t, c = stack.coupling_n_per_v, stack.capacitance_f
    return np.asarray(t * internal_voltage - t**2 / c * displacement, dtype=np.float64)


def build_strut_plant_model(car: QuarterCarParams, law: StackLaw) -> CoupledModel:
    """The quarter car with the stack as its announced mechanical law.

    States ``[x1, x1', x2, x2', x, x']``; known inputs: road height ``x0`` [m] and the
    stack's residual force ``f_r`` [N] (piecewise linear).
    """
    k2, b2 = car.spring_stiffness_n_per_m, car.strut_damping_n_s_per_m
    m, b, k = law.mass_kg, law.damping_n_s_per_m, law.stiffness_n_per_m
    ns = 6
    strut = np.array([k2, b2, -k2, -b2, -k2, -b2])  # F (eq. 19)
    passed_on = np.array([0.0, 0.0, 0.0, 0.0, k, b])  # F_tr = k_oc x + b x' + f_r
    a = _car_rows(car, strut, passed_on)
    a[4, 5] = 1.0
    a[5] = (strut - passed_on) / m  # eq. 3 with the open-circuit law
    b_in, b_rate, init = _road_inputs(car, ns, 3)  # inputs [x0, f_r, v_h (unused)]
    b_in[1, 1] = -1.0 / car.unsprung_mass_kg
    b_in[5, 1] = -1.0 / m
    system = FohSystem(a=a, b=b_in, b_rate=b_rate)
    nz = system.n_augmented
    return CoupledModel(
        system=system,
        state_names=(*_CAR_STATES, *_STACK_STATES),
        known_names=('road_height', 'residual_force'),
        output_rows={
            'force': np.concatenate([strut, np.zeros(nz - ns)]),
            'blocked_force': np.concatenate([strut[:4], np.zeros(nz - 4)]),  # F with x = x' = 0
        },
        energy_weights=(),
        charge_row=np.zeros(nz),
        initial_state_map=init,
        transducer=TransducerParams(hysteresis=HysteresisParams.disabled()),
        conductance_s=0.0,
    )


def build_rigid_plant_model(car: QuarterCarParams) -> CoupledModel:
    """The quarter car alone, the stack compression a known input: states ``[x1, x1', x2, x2']``.

    Known inputs: road height ``x0`` and stack compression ``x`` [m], both piecewise linear.
    The stack passes on the strut force (its inertia neglected).
    """
    m1, m2 = car.unsprung_mass_kg, car.sprung_mass_kg
    k2, b2 = car.spring_stiffness_n_per_m, car.strut_damping_n_s_per_m
    ns = 4
    strut_states = np.array([k2, b2, -k2, -b2])
    a = _car_rows(car, strut_states, strut_states)  # the stack passes the strut force on
    b_in, b_rate, init = _road_inputs(car, ns, 3)  # inputs [x0, x, v_h (unused)]
    b_in[1, 1] = k2 / m1
    b_in[3, 1] = -k2 / m2
    b_rate[1, 1] = b2 / m1
    b_rate[3, 1] = -b2 / m2
    system = FohSystem(a=a, b=b_in, b_rate=b_rate)
    nz = system.n_augmented
    return CoupledModel(
        system=system,
        state_names=_CAR_STATES,
        known_names=('road_height', 'stack_compression'),
        output_rows={'force': np.concatenate([strut_states, [0.0, -k2, 0.0], np.zeros(3)])},
        energy_weights=(),
        charge_row=np.zeros(nz),
        initial_state_map=init,
        transducer=TransducerParams(hysteresis=HysteresisParams.disabled()),
        conductance_s=0.0,
    )


@dataclass
class PlantFrame:
    """Samples of the quarter-car plant: strut force and blocked force [N], the car's displacements [m].

    ``blocked_force`` is `StrutLaw`'s ``F_b`` (``force`` with the stack's stroke at zero);
    without a `StackLaw` the plant has no stack stroke and it equals ``force``.
    """

    force: FloatArray
    blocked_force: FloatArray
    unsprung_displacement: FloatArray
    sprung_displacement: FloatArray


class QuarterCarPlant:
    """The quarter car for a split bench: road and the stack's residual force in, the strut's
    blocked force (and its own strut force) out.

    With a `StackLaw` the stack is carried as that linear element and only its residual
    force comes from the transducer (in the node bench frames late: only the masses see it,
    and they move slowly); the stack itself is driven by ``blocked_force`` through the strut
    (`build_strut_driven_model`). Without one the stack is rigid.
    """

    def __init__(self, car: QuarterCarParams, sample_period_s: float, law: StackLaw | None = None) -> None:
        self.car = car
        self.law = law
        model = build_rigid_plant_model(car) if law is None else build_strut_plant_model(car, law)
        self._sim = StepSimulator(model, sample_period_s)

    def advance(self, road_height: FloatArray, residual_force_n: FloatArray | None = None) -> PlantFrame:
        """Advance over the samples of ``road_height`` (the residual force defaults to 0)."""
        road = np.asarray(road_height, dtype=np.float64)
        rigid_or_unset = self.law is None or residual_force_n is None
        second = np.zeros_like(road) if rigid_or_unset else np.asarray(residual_force_n, dtype=np.float64)
        frame = self._sim.advance(np.column_stack([road, second]))
        force = frame.output('force')
        return PlantFrame(
            force=force,
            blocked_force=force if self.law is None else frame.output('blocked_force'),
            unsprung_displacement=frame.state('unsprung_displacement'),
            sprung_displacement=frame.state('sprung_displacement'),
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
