"""road_generator: the ISO 8608 road (or a given profile) as /road/height frames; owns sim time."""

from __future__ import annotations

from typing import Any

from ..core import ParameterError, ProfileRoad, RoadGenerator, RoadParams
from ..csvio import InputFileError, read_columns
from ..frames import Frame
from .lifecycle import run_node
from .parameters import NodeStartupError, declare_dataclass
from .source import FrameSource

__all__ = ['RoadGeneratorNode', 'main']


class RoadGeneratorNode(FrameSource):
    """Publishes ``[road_height_m, road_rate_m_per_s]`` frames on ``/road/height``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('road_generator', **kwargs)
        params: RoadParams = declare_dataclass(
            self, RoadParams, 'road.', {'waviness': (0.5, 4.0)}, given={'sample_rate_hz': self.sample_rate_hz}
        )
        profile_file = str(self._declare('profile_file', '', 'CSV with time_s, road_height_m ("" = ISO noise)'))
        self.source: RoadGenerator | ProfileRoad
        if profile_file:
            try:
                cols = read_columns(profile_file, ('time_s', 'road_height_m'))
                self.source = ProfileRoad(cols['time_s'], cols['road_height_m'], self.sample_rate_hz)
            except (InputFileError, ParameterError) as exc:
                raise NodeStartupError(str(exc)) from exc
            if self.source.samples_available < self.total_samples:
                msg = (
                    f'profile_file {profile_file} covers {self.source.duration_s:.3f} s, '
                    f'shorter than duration_s {self.duration_s}'
                )
                raise NodeStartupError(msg)
        else:
            self.source = RoadGenerator(params)
        self.output = self.frame_publisher('/road/height')

    def produce(self, sequence: int, first_sample: int, n_samples: int) -> Frame:
        road = self.source.generate(n_samples)
        return Frame.of(
            sequence,
            first_sample * self.sample_period_s,
            self.sample_period_s,
            road_height_m=road.height,
            road_rate_m_per_s=road.rate,
        )


def main(args: list[str] | None = None) -> int:
    return run_node(RoadGeneratorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
