"""harvester: the load on the stack's leads, a resistor or an interface circuit (MODEL.md 8).

It announces its law once on the latched ``/load/law`` (JSON: ``circuit`` and its
parameters), which the transducer closes its electrical port with inside every step. The
resistor then takes the voltage frames and returns its current ``v_p / R``, power and
energy. An interface circuit (``circuit:=bridge|sshi_parallel|sshi_series|sece`` and its
parameters, ``gamma:=0.8`` ...)
also takes the state the transducer's step closed it with (``/stack/circuit``), holds that
current to its own port law sample by sample, and publishes its storage (``/harvester/
storage``: storage voltage and energy, the energy so far into the DC load, the diodes and
the switch, the sensor node's wakes).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from std_msgs.msg import String

from ..contract import LAW_RUN_KEY
from ..core import LoadParams, ResistiveLoad
from ..core.harvester import law_of, port_current, port_current_scale
from ..core.params import CircuitParams
from ..frames import Frame, FrameJoiner
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import declare_dataclass
from .qos import topic_qos

__all__ = ['CURRENT_TOLERANCE', 'HarvesterNode', 'main']

#: Disagreement between the transducer's current and the circuit's own law that stops the run,
#: relative to what the law's current is computed from (`port_current_scale`).
CURRENT_TOLERANCE = 1e-9


class HarvesterNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('harvester', **kwargs)
        self.params: LoadParams = declare_dataclass(self, LoadParams, 'load.')
        # circuit:=bridge and the circuit's parameters at the top (gamma:=0.8, ...); the
        # resistor keeps its load.resistance_ohm
        self.circuit: CircuitParams = declare_dataclass(
            self, CircuitParams, '', given={'resistance_ohm': self.params.resistance_ohm}
        )
        h = 1.0 / self.sample_rate_hz
        self.load = ResistiveLoad(self.params, h)
        law = self.create_publisher(String, '/load/law', topic_qos('/load/law'))
        announced = law_of(self.circuit) | ({LAW_RUN_KEY: self.run_token} if self.run_token else {})
        law.publish(String(data=json.dumps(announced)))
        self._law_pub = law
        self.current_pub = self.frame_publisher('/load/current')
        self._next = 0
        if self.circuit.is_resistive:
            self.subscribe_frames('/stack/voltage', self._on_voltage, polled=True)  # no loop waits on the load
            return
        self.storage_pub = self.frame_publisher('/harvester/storage')
        self._totals = np.zeros(4)  # energy so far into the DC load, the diodes, the switch; wakes
        self.joiner = FrameJoiner(('/stack/voltage', '/stack/circuit'), self._on_port)
        for topic in self.joiner.topics:
            self.subscribe_frames(topic, lambda frame, topic=topic: self._join(topic, frame), polled=True)

    def _on_voltage(self, frame: Frame) -> None:
        if frame.sequence != self._next:
            if frame.sequence > self._next:
                self.fail(f'voltage frame {frame.sequence} arrived before frame {self._next}')
            return
        out = self.load.consume(frame.channel('voltage_V'))
        self.publish_frame(
            self.current_pub,
            Frame.of(
                frame.sequence,
                frame.t0_s,
                frame.period_s,
                current_A=out.current,
                power_W=out.power,
                energy_J=out.energy,
            ),
        )
        self.last_sequence = frame.sequence
        self._next += 1

    def _join(self, topic: str, frame: Frame) -> None:
        if frame.sequence >= self._next:
            self.joiner.add(topic, frame)

    def _on_port(self, sequence: int, frames: dict[str, Frame]) -> None:
        voltage_frame, state = frames['/stack/voltage'], frames['/stack/circuit']
        voltage = voltage_frame.channel('voltage_V')
        storage_v = state.channel('storage_voltage_V')
        inductor = state.channel('inductor_current_A')
        mode = state.channel('mode')
        current = port_current(self.circuit, mode, voltage, storage_v, inductor)
        theirs = state.channel('current_A')
        if theirs.shape != voltage.shape:
            self.fail(f'circuit frame {sequence} has {theirs.size} samples, its voltage frame {voltage.size}')
        scale = max(port_current_scale(self.circuit, mode, voltage, storage_v, inductor), 1e-15)
        if float(np.max(np.abs(theirs - current))) > CURRENT_TOLERANCE * scale:
            worst = int(np.argmax(np.abs(theirs - current)))
            self.fail(
                f'the transducer closed frame {sequence} with a current the {self.circuit.circuit} law does not give '
                f'(sample {worst}: {theirs[worst]:.6g} A, the law {current[worst]:.6g} A)'
            )
        power = voltage * current
        energy = self.load.integrator.add(power)  # the resistor's rule, on the circuit's power
        t0, h = voltage_frame.t0_s, voltage_frame.period_s
        self.publish_frame(
            self.current_pub, Frame.of(sequence, t0, h, current_A=current, power_W=power, energy_J=energy)
        )
        steps_in = np.column_stack([state.channel(c) for c in ('dc_load_J', 'diodes_J', 'switch_J', 'sensor_wakes')])
        totals = self._totals + np.cumsum(steps_in, axis=0)
        self._totals = totals[-1].copy()
        stored = np.zeros_like(storage_v) if self.circuit.holds_voltage else 0.5 * self.circuit.storage_f * storage_v**2
        self.publish_frame(
            self.storage_pub,
            Frame.of(
                sequence,
                t0,
                h,
                storage_voltage_V=storage_v,
                storage_J=stored,
                dc_load_J=totals[:, 0],
                diodes_J=totals[:, 1],
                switch_J=totals[:, 2],
                inductor_current_A=inductor,
                sensor_wakes=totals[:, 3],
            ),
        )
        self.last_sequence = sequence
        self._next = sequence + 1


def main(args: list[str] | None = None) -> int:
    return run_node(HarvesterNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
