"""player: a bag's road or force frames, republished in lockstep; owns sim time in a replay.

It stands in for the road generator (``/road/height``: a recorded road into the quarter
car) or the UTM (``/stack/force``: a recorded or imported force into the transducer). The
frames go out as they were recorded (same sequence numbers, same sim time), under the same
credit window as any source, so a replay computes what the recorded run computed.
"""

from __future__ import annotations

from typing import Any

from ..bag import BagError, read_frame_topics
from ..contract import REPLAYABLE
from ..frames import Frame
from .lifecycle import run_node
from .parameters import NodeStartupError
from .source import FrameSource

__all__ = ['PlayerNode', 'main']


class PlayerNode(FrameSource):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('player', **kwargs)
        bag_path = str(self._declare('bag_path', '', 'the bag to replay'))
        topic = str(self._declare('topic', '', 'topic to replay ("" = /road/height if recorded, else /stack/force)'))
        if not bag_path:
            raise NodeStartupError('parameter bag_path is required')
        if topic and topic not in REPLAYABLE:
            raise NodeStartupError(f'parameter topic must be one of {", ".join(REPLAYABLE)}, got {topic!r}')
        try:
            frames = read_frame_topics(bag_path, {topic} if topic else set(REPLAYABLE))
        except BagError as exc:
            raise NodeStartupError(str(exc)) from exc
        if not topic:
            topic = next((t for t in REPLAYABLE if t in frames), '')
        if topic not in frames or not frames[topic]:
            raise NodeStartupError(f'{bag_path}: records no {topic or " or ".join(REPLAYABLE)} frames to replay')
        self.frames: list[Frame] = frames[topic]
        # the run is the recording's: its frames, its sample period, its length
        self.frame_size = self.frames[0].n_samples
        self.sample_period_s = self.frames[0].period_s
        self.total_samples = sum(f.n_samples for f in self.frames)
        self.total_frames = len(self.frames)
        self.topic = topic
        self.output = self.frame_publisher(topic)

    def produce(self, sequence: int, first_sample: int, n_samples: int) -> Frame:
        return self.frames[sequence]


def main(args: list[str] | None = None) -> int:
    return run_node(PlayerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
