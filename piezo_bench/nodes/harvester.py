"""harvester: the resistive load. Voltage in; current, harvested power and energy out."""

from __future__ import annotations

from typing import Any

from std_msgs.msg import Float64

from ..core import LoadParams, ResistiveLoad
from ..frames import Frame
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import declare_dataclass
from .qos import topic_qos

__all__ = ['HarvesterNode', 'main']


class HarvesterNode(BenchNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('harvester', **kwargs)
        self.params: LoadParams = declare_dataclass(self, LoadParams, 'load.')
        self.load = ResistiveLoad(self.params, 1.0 / self.sample_rate_hz)
        law = self.create_publisher(Float64, '/load/law', topic_qos('/load/law'))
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
