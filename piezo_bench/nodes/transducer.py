"""transducer: the PE two-port. Force in; displacement/velocity and voltage out.

The electrical port is closed inside every step with the harvester's announced circuit law
(``/load/law``: the resistor's ``i_p = v_p / R``, or an interface circuit of MODEL.md
section 8 with its parameters, whose diodes and rings switch at their exact instants inside
the step), so splitting the load into its own node does not change the physics; the
harvester's current is checked against it frame by frame, and with a circuit the state the
step closed it with goes out on ``/stack/circuit`` for the harvester to check in turn. Likewise the
stack announces its own mechanical port law (``/stack/law``: ``m``, ``b``, ``k + T^2/C``)
for the quarter car, and sends with its motion the slow residual force ``T v_t - (T^2/C) x``
that the law leaves out.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from ..contract import parse_law, split_law
from ..core import (
    HysteresisParams,
    ParameterError,
    StackLaw,
    StepSimulator,
    TransducerParams,
    build_force_driven_model,
    warm_up_kernels,
)
from ..core.circuits import CircuitFrame, CircuitSimulator, build_circuit_model
from ..core.harvester import port_current_scale
from ..core.params import CircuitParams, LoadParams
from ..core.quarter_car import residual_force
from ..frames import Frame, encode_into
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import declare_dataclass
from .qos import topic_qos

__all__ = ['TransducerNode', 'main']

#: Relative disagreement between the harvester's current and G v_p that stops the run.
CURRENT_TOLERANCE = 1e-9


class TransducerNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('transducer', **kwargs)
        params: TransducerParams = declare_dataclass(self, TransducerParams, 'stack.')
        if not bool(self._declare('stack.hysteresis.enabled', True, 'use the play-operator element')):
            params = TransducerParams(**{**params.__dict__, 'hysteresis': HysteresisParams.disabled()})
        self.params = params
        self.substeps = int(self._declare('substeps', 1, 'exact sub-steps per sample', (1, 1000)))
        self.check_load_current = bool(
            self._declare('check_load_current', True, "check the harvester's current against G v_p every frame")
        )
        self.sim: StepSimulator | CircuitSimulator | None = None
        self.law: dict[str, object] | None = None
        self.circuit_pub: Any = None
        self._force: dict[int, Frame] = {}
        # the current the load's law gives for each voltage frame sent, and the scale of its
        # rounding (`port_current_scale`: a conducting bridge's current is a small difference)
        self._law_current: dict[int, tuple[np.ndarray, float]] = {}
        self._next = 0
        self.motion_pub = self.frame_publisher('/stack/motion')
        self.voltage_pub = self.frame_publisher('/stack/voltage')
        self.energy_pub = self.frame_publisher('/stack/energy')
        law = StackLaw.of(self.params)
        self._law_pub = self.create_publisher(Float64MultiArray, '/stack/law', topic_qos('/stack/law'))
        self._law_pub.publish(
            encode_into(
                Float64MultiArray(),
                Frame.of(
                    0,
                    0.0,
                    0.0,
                    mass_kg=[law.mass_kg],
                    damping_n_s_per_m=[law.damping_n_s_per_m],
                    stiffness_n_per_m=[law.stiffness_n_per_m],
                ),
                MultiArrayDimension,
            )
        )
        self.create_subscription(String, '/load/law', self._on_law, topic_qos('/load/law'))
        self.subscribe_frames('/stack/force', self._on_force)
        if self.check_load_current:
            self.subscribe_frames('/load/current', self._on_current, polled=True)  # a check: nothing waits on it
        warm_up_kernels()  # loading the kernels belongs to start-up, not to the first frame

    def _on_law(self, msg: String) -> None:
        try:
            law, run = split_law(parse_law(msg.data))
            self.refuse_other_run('/load/law', run)
            circuit = CircuitParams(**law)  # type: ignore[arg-type]
        except (ValueError, TypeError) as exc:  # ParameterError is a ValueError
            self.fail(f'load law rejected: {exc}')
        if self.law is not None:
            if law != self.law:
                domain = os.environ.get('ROS_DOMAIN_ID', '0')
                self.fail(
                    f'the load changed its law mid-run ({self.law} -> {law}): a second harvester on '
                    f'ROS_DOMAIN_ID={domain}?'
                )
            return
        self.law = law
        h = 1.0 / self.sample_rate_hz
        try:
            if circuit.is_resistive:
                g = LoadParams(circuit.resistance_ohm).conductance_s
                self.sim = StepSimulator(build_force_driven_model(self.params, g), h, self.substeps)
            else:
                model = build_circuit_model(build_force_driven_model(self.params, 0.0), circuit)
                self.sim = CircuitSimulator(model, h, self.substeps)
                self.circuit_pub = self.frame_publisher('/stack/circuit')
        except ParameterError as exc:
            self.fail(f'load law rejected: {exc}')
        self._advance()

    def _on_force(self, frame: Frame) -> None:
        if frame.sequence >= self._next:
            self._force[frame.sequence] = frame
            self._advance()

    def _advance(self) -> None:
        if self.sim is None:
            return
        while self._next in self._force:
            k = self._next
            force_frame = self._force.pop(k)
            if abs(force_frame.period_s * self.sample_rate_hz - 1.0) > 1e-9:
                self.fail(f'force frame {k} has period {force_frame.period_s} s, expected {1 / self.sample_rate_hz}')
            force = force_frame.channel('force_N')
            out = self.sim.advance(force[:, None])
            velocity = out.output('velocity')
            voltage = out.output('voltage')
            t0, h = force_frame.t0_s, force_frame.period_s
            displacement = out.output('displacement')
            self.publish_frame(
                self.motion_pub,
                Frame.of(
                    k,
                    t0,
                    h,
                    displacement_m=displacement,
                    velocity_m_per_s=velocity,
                    residual_force_N=residual_force(self.params, displacement, out.state('internal_voltage')),
                ),
            )
            self.publish_frame(self.voltage_pub, Frame.of(k, t0, h, voltage_V=voltage))
            current = None
            if isinstance(out, CircuitFrame):
                current = out.output('current')
                self.publish_frame(
                    self.circuit_pub,
                    Frame.of(
                        k,
                        t0,
                        h,
                        current_A=current,
                        mode=out.modes.astype(np.float64),
                        inductor_current_A=out.inductor_current,
                        storage_voltage_V=out.storage_voltage,
                        dc_load_J=out.energy[:, 3],
                        diodes_J=out.energy[:, 4],
                        switch_J=out.energy[:, 5],
                        sensor_wakes=out.wakes,
                    ),
                )
            self.publish_frame(
                self.energy_pub,
                Frame.of(
                    k,
                    t0,
                    h,
                    mechanical_J=out.energy[:, 0],
                    electrical_J=out.energy[:, 1],
                    damping_J=out.energy[:, 2],
                    hysteresis_J=out.dissipated,
                    stored_J=out.stored_energy,
                    p_mec_W=force * velocity,
                ),
            )
            if self.check_load_current:
                # the announced law applied to the very voltage the load was sent; not the
                # model's own current, which is G v_p too but is summed from the states in
                # another order: once the current has decayed far below the states (a step
                # after a few RC times) their rounding alone exceeded the tolerance
                if isinstance(out, CircuitFrame):
                    scale = port_current_scale(
                        out.circuit.params, out.modes, voltage, out.storage_voltage, out.inductor_current
                    )
                else:  # the resistor
                    assert self.law is not None  # the model was built with it
                    current = LoadParams(float(self.law['resistance_ohm'])).conductance_s * voltage  # type: ignore[arg-type]
                    scale = float(np.max(np.abs(current), initial=0.0))
                assert current is not None
                self._law_current[k] = (current, scale)
            self.last_sequence = k
            self._next += 1

    def _on_current(self, frame: Frame) -> None:
        law = self._law_current.pop(frame.sequence, None)
        if law is None:
            return
        expected, scale = law[0], max(law[1], 1e-15)
        theirs = frame.channel('current_A')
        if expected.shape != theirs.shape or float(np.max(np.abs(expected - theirs))) > CURRENT_TOLERANCE * scale:
            self.fail(f'load current of frame {frame.sequence} disagrees with its announced port law')


def main(args: list[str] | None = None) -> int:
    return run_node(TransducerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
