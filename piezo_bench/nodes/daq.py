"""daq: the dSpace MicroLabBox emulation. Ideal port signals in, measured signals out."""

from __future__ import annotations

from typing import Any

from ..contract import inputs_of
from ..core import DaqParams, MeasurementChain
from ..frames import Frame, FrameJoiner
from .bench_node import BenchNode
from .lifecycle import run_node
from .parameters import declare_dataclass

__all__ = ['DaqNode', 'main']

INPUTS = inputs_of('daq')


class DaqNode(BenchNode):
    """Samples force, stroke, voltage and the shunt's sense voltage (MODEL.md section 4)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('daq', **kwargs)
        self.params: DaqParams = declare_dataclass(
            self, DaqParams, 'daq.', {'adc_bits': (2, 32)}, given={'sample_rate_hz': self.sample_rate_hz}
        )
        self.chain = MeasurementChain(self.params)
        self.measured_pub = self.frame_publisher('/daq/measured')
        self.joiner = FrameJoiner(INPUTS, self._on_frames)
        self._clipping_reported: set[str] = set()
        for topic in INPUTS:
            self.subscribe_frames(topic, lambda frame, topic=topic: self.joiner.add(topic, frame), polled=True)
        # the first log call of a process costs ~40 ms (rclpy looks up its caller through
        # inspect); made here, at start-up, the clipping warning does not stall a frame
        p = self.params
        self.get_logger().info(
            f'{p.adc_bits}-bit ADC over +-{p.adc_range_v} V at {p.sample_rate_hz} Hz, '
            f'order-{p.filter_order} Butterworth low-pass at {p.filter_cutoff_hz} Hz'
        )

    def _on_frames(self, sequence: int, frames: dict[str, Frame]) -> None:
        force = frames['/stack/force']
        if abs(force.period_s * self.params.sample_rate_hz - 1.0) > 1e-9:
            self.fail(f'frames arrive at {1 / force.period_s} Hz, the DAQ samples at {self.params.sample_rate_hz} Hz')
        m = self.chain.process(
            force.channel('force_N'),
            frames['/stack/motion'].channel('displacement_m'),
            frames['/stack/voltage'].channel('voltage_V'),
            frames['/load/current'].channel('current_A'),
        )
        for channel, count in m.clipped.items():
            if count and channel not in self._clipping_reported:
                self._clipping_reported.add(channel)
                self.get_logger().warning(
                    f'{channel} channel beyond the ADC range of +-{self.params.adc_range_v} V from frame {sequence} on '
                    '(saturated samples are counted; the total is logged at shutdown)'
                )
        self.publish_frame(
            self.measured_pub,
            Frame.of(
                sequence,
                force.t0_s,
                force.period_s,
                force_N=m.force,
                displacement_m=m.displacement,
                velocity_m_per_s=m.velocity,
                voltage_V=m.voltage,
                current_A=m.current,
                sense_voltage_V=m.sense_voltage,
            ),
        )
        self.last_sequence = sequence

    def close(self) -> None:
        clipped = {name: count for name, count in self.chain.clipped_total.items() if count}
        if clipped:
            self.get_logger().warning(f'saturated ADC samples per channel: {clipped}')


def main(args: list[str] | None = None) -> int:
    return run_node(DaqNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
