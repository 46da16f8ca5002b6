"""Contract checks at the boundary: each frame an outside node sends, held to the topic contract.

A node of one's own (``--external``) is trusted with nothing: the runner checks every frame
it publishes as it arrives — that it is a frame at all, its channels (names, and so units)
are the contract's, its sequence number is the next one, its length, sample period and sim
time are the run's, and its values are finite. The first violation is one line that names
what was wrong; the runner stops the run with it. No ROS import.
"""

from __future__ import annotations

import math

import numpy as np

from .contract import TOPICS
from .frames import FrameError, decode_cdr

__all__ = ['ContractError', 'FrameCheck']


class ContractError(ValueError):
    """A frame breaks the topic contract; the message says how."""


class FrameCheck:
    """The checks of one frame topic of one run: call `check` with each serialized frame, in order."""

    def __init__(self, topic: str, frame_size: int, sample_period_s: float, total_frames: int) -> None:
        self.topic = topic
        self.channels = TOPICS[topic].channel_names
        self.frame_size = frame_size
        self.sample_period_s = sample_period_s
        self.total_frames = total_frames
        self.next_sequence = 0

    @property
    def last_sequence(self) -> int:
        return self.next_sequence - 1

    def check(self, raw: bytes | memoryview) -> None:
        """Raise `ContractError` unless ``raw`` is the frame the contract and the run expect next."""
        try:
            frame = decode_cdr(raw)
        except FrameError as exc:
            msg = f'not a frame ({exc})'
            raise ContractError(msg) from None
        k = frame.sequence
        if frame.channels != self.channels:
            msg = f'frame {k} has channels {", ".join(frame.channels)}; the contract says {", ".join(self.channels)}'
            raise ContractError(msg)
        if k != self.next_sequence:
            what = 'skipped' if k > self.next_sequence else 'repeated'
            msg = f'frame {k} came where frame {self.next_sequence} was due (a sequence number {what})'
            raise ContractError(msg)
        if k >= self.total_frames:
            msg = f'frame {k} is beyond the run, whose last frame is {self.total_frames - 1}'
            raise ContractError(msg)
        first = k * self.frame_size
        is_last = k == self.total_frames - 1  # the last frame holds what is left: 1 to frame_size samples
        if frame.n_samples != self.frame_size and not (is_last and 0 < frame.n_samples < self.frame_size):
            msg = f"frame {k} has {frame.n_samples} samples; the run's frames have {self.frame_size}"
            raise ContractError(msg)
        h = self.sample_period_s
        if not math.isclose(frame.period_s, h, rel_tol=1e-12, abs_tol=0.0):
            msg = f'frame {k} has sample period {frame.period_s!r} s; the bench samples every {h!r} s'
            raise ContractError(msg)
        if not math.isclose(frame.t0_s, first * h, rel_tol=1e-12, abs_tol=1e-12):
            msg = f'frame {k} starts at sim time {frame.t0_s!r} s; its first sample is at {first * h!r} s'
            raise ContractError(msg)
        finite = np.isfinite(frame.values).all(axis=1)
        if not finite.all():
            bad = [c for c, ok in zip(frame.channels, finite, strict=True) if not ok]
            msg = f'frame {k} holds non-finite values in {", ".join(bad)}'
            raise ContractError(msg)
        self.next_sequence = k + 1
