"""transducer: the PE two-port. Force in; displacement/velocity and voltage out.

What drives the stack (``driven_by``): ``force``, the force on it (``/stack/force``: the
UTM, or a player); or ``strut``, the quarter car's strut (its announced ``/strut/law``,
spring and damper in series with the stack, and the strut's blocked force on
``/strut/drive``), when the node closes the strut force ``F = F_b - k2 x - b2 x'`` inside its
step and publishes it on ``/stack/force``.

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
from std_msgs.msg import Float64MultiArray, String

from ..contract import parse_law, split_law
from ..core import (
    HysteresisParams,
    ParameterError,
    StackLaw,
    StepSimulator,
    StrutLaw,
    TransducerParams,
    build_force_driven_model,
    build_strut_driven_model,
    warm_up_kernels,
)
from ..core.circuits import CircuitFrame, CircuitSimulator, build_circuit_model
from ..core.harvester import port_current_scale
from ..core.params import CircuitParams, LoadParams
from ..core.quarter_car import residual_force
from ..frames import Frame, decode
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import NodeStartupError, declare_dataclass
from .qos import topic_qos

__all__ = ['TransducerNode', 'main']

#: Relative disagreement between the harvester's current and G v_p that stops the run.
CURRENT_TOLERANCE = 1e-9
#: What can drive the stack, and the frame topic and channel each comes on.
DRIVES = {'force': ('/stack/force', 'force_N'), 'strut': ('/strut/drive', 'blocked_force_N')}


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
        self.driven_by = str(
            self._declare('driven_by', 'force', "'force': /stack/force drives the stack; 'strut': the car's strut")
        )
        if self.driven_by not in DRIVES:
            raise NodeStartupError(f'parameter driven_by must be force or strut, got {self.driven_by!r}')
        self.sim: StepSimulator | CircuitSimulator | None = None
        self.law: dict[str, object] | None = None
        self.circuit: CircuitParams | None = None
        self.strut: StrutLaw | None = None
        self.circuit_pub: Any = None
        self.force_pub: Any = None  # the strut force, when the strut drives the stack
        self._force: dict[int, Frame] = {}
        # the current the load's law gives for each voltage frame sent, and the scale of its
        # rounding (`port_current_scale`: a conducting bridge's current is a small difference)
        self._law_current: dict[int, tuple[np.ndarray, float]] = {}
        self._next = 0
        self.motion_pub = self.frame_publisher('/stack/motion')
        self.voltage_pub = self.frame_publisher('/stack/voltage')
        self.energy_pub = self.frame_publisher('/stack/energy')
        law = StackLaw.of(self.params)
        self._law_pub = self.latch_law(
            '/stack/law',
            mass_kg=law.mass_kg,
            damping_n_s_per_m=law.damping_n_s_per_m,
            stiffness_n_per_m=law.stiffness_n_per_m,
        )
        self.create_subscription(String, '/load/law', self._on_law, topic_qos('/load/law'))
        if self.driven_by == 'strut':
            self.force_pub = self.frame_publisher('/stack/force')
        # read in either drive: a car's strut law reaching a force-driven stack is a set-up error
        self.create_subscription(Float64MultiArray, '/strut/law', self._on_strut, topic_qos('/strut/law'))
        self.subscribe_frames(DRIVES[self.driven_by][0], self._on_force)
        if self.check_load_current:
            self.subscribe_frames('/load/current', self._on_current, polled=True)  # a check: nothing waits on it
        warm_up_kernels()  # loading the kernels belongs to start-up, not to the first frame

    def _on_strut(self, msg: Float64MultiArray) -> None:
        if self.driven_by != 'strut':
            self.fail(
                'a quarter car announces its strut on /strut/law, but this transducer is driven_by:=force '
                '(/stack/force): start it with -p driven_by:=strut, as config/road.yaml does'
            )
        law = decode(msg)
        announced = StrutLaw(float(law.channel('stiffness_n_per_m')[0]), float(law.channel('damping_n_s_per_m')[0]))
        if self.strut is not None:
            if announced != self.strut:
                self.fail(f'the strut changed its port law mid-run ({self.strut} -> {announced})')
            return
        self.strut = announced
        self._build()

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
        self.circuit = circuit
        self._build()

    def _build(self) -> None:
        """The stack's step, once the laws of both its ports are known."""
        if self.law is None or (self.driven_by == 'strut' and self.strut is None):
            return
        circuit, strut = self.circuit, self.strut
        assert circuit is not None  # set with the law
        h = 1.0 / self.sample_rate_hz

        def stack(g: float) -> Any:
            if strut is None:
                return build_force_driven_model(self.params, g)
            return build_strut_driven_model(self.params, g, strut)

        try:
            if circuit.is_resistive:
                g = LoadParams(circuit.resistance_ohm).conductance_s
                self.sim = StepSimulator(stack(g), h, self.substeps)
            else:
                self.sim = CircuitSimulator(build_circuit_model(stack(0.0), circuit), h, self.substeps)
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
            out = self.sim.advance(force_frame.channel(DRIVES[self.driven_by][1])[:, None])
            force = out.output('force')  # the strut's, or the driving force again
            velocity = out.output('velocity')
            voltage = out.output('voltage')
            t0, h = force_frame.t0_s, force_frame.period_s
            displacement = out.output('displacement')
            if self.force_pub is not None:
                self.publish_frame(self.force_pub, Frame.of(k, t0, h, force_N=force))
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
                    assert self.circuit is not None  # the model was built with it
                    current = LoadParams(self.circuit.resistance_ohm).conductance_s * voltage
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
