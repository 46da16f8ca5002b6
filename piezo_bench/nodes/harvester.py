"""harvester: the resistive load. Voltage in; current, harvested power and energy out."""

from __future__ import annotations

from typing import Any

from std_msgs.msg import Float64

from ..core import LoadParams, ResistiveLoad
from ..frames import Frame
from .plumbing import BenchNode, declare_dataclass, latched_qos, run_node

__all__ = ['HarvesterNode', 'main']


class HarvesterNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('harvester', **kwargs)
        self.params: LoadParams = declare_dataclass(self, LoadParams, 'load.')
        self.sample_rate_hz = float(self._declare('sample_rate_hz', 1000.0, 'sample rate [Hz]', (1.0, 1e6)))
        self.load = ResistiveLoad(self.params, 1.0 / self.sample_rate_hz)
        law = self.create_publisher(Float64, '/load/law', latched_qos())
        law.publish(Float64(data=self.load.conductance_s))
        self._law_pub = law
        self.current_pub = self.frame_publisher('/load/current')
        self.subscribe_frames('/stack/voltage', self._on_voltage, polled=True)  # no loop waits on the load
        self._next = 0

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


def main(args: list[str] | None = None) -> int:
    return run_node(HarvesterNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
