"""Frames: N consecutive samples of named signals, and their encoding in a standard message.

A frame travels as a ``std_msgs/msg/Float64MultiArray`` (the only common_interfaces type
that carries a float64 block with a self-describing layout):

- ``layout.data_offset = 3`` and ``data[0:3] = [sequence, t0_s, period_s]``: the frame's
  sequence number, the sim time of its first sample [s] and the sample period [s];
- ``layout.dim[0]``: ``label`` = the channel names joined by ``,`` (SI units in the
  names), ``size`` = channels, ``stride`` = channels * samples;
- ``layout.dim[1]``: ``label = 'sample'``, ``size`` = samples, ``stride`` = samples;
- ``data[3:]``: the samples, channel-major (all of channel 0, then channel 1, ...).

This module has no ROS imports: `encode_into` and `decode` work on any object with that
message's attributes (an rclpy message or a message decoded by rosbags); `encode_cdr` and
`decode_cdr` write and read the serialized message (CDR, little endian) directly, which
spares the nodes and the recorder the Python message objects.
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    'CREDIT_WINDOW_FRAMES',
    'HEADER_LENGTH',
    'MAX_DURATION_S',
    'Frame',
    'FrameError',
    'FrameHeader',
    'FrameJoiner',
    'decode',
    'decode_cdr',
    'encode_cdr',
    'encode_into',
    'frame_header',
    'frame_info',
]

FloatArray = NDArray[np.float64]

HEADER_LENGTH = 3

#: Default credit window: how many frames a source may run ahead of its slowest sink. Wide
#: enough that the 20 ms polls of harvester, DAQ and monitor in a row never hold the source
#: back; the frame topics keep twice as many (see ``contract.qos_spec``).
CREDIT_WINDOW_FRAMES = 256

#: The longest run a bench takes [s] (116 days of sim time), on every engine.
MAX_DURATION_S = 1e7


class FrameError(ValueError):
    """A message does not hold a well-formed frame."""


@dataclass
class Frame:
    """``values[c]`` is channel ``channels[c]`` at samples ``t0_s + i * period_s``."""

    sequence: int
    t0_s: float
    period_s: float
    channels: tuple[str, ...]
    values: FloatArray  # shape (len(channels), n_samples)

    @property
    def n_samples(self) -> int:
        return int(self.values.shape[1])

    def channel(self, name: str) -> FloatArray:
        try:
            return np.asarray(self.values[self.channels.index(name)])
        except ValueError:
            msg = f'frame has no channel {name!r} (channels: {", ".join(self.channels)})'
            raise FrameError(msg) from None

    def times(self) -> FloatArray:
        return np.asarray(self.t0_s + np.arange(self.n_samples) * self.period_s, dtype=np.float64)

    @classmethod
    def of(cls, sequence: int, t0_s: float, period_s: float, **channels: FloatArray) -> Frame:
        names = tuple(channels)
        values = np.vstack([np.asarray(channels[name], dtype=np.float64) for name in names])
        return cls(sequence, t0_s, period_s, names, values)


def _frame(block: FloatArray, channels: tuple[str, ...], n_samples: int) -> Frame:
    """The frame of a decoded block ``[sequence, t0_s, period_s, samples...]`` (its header checked)."""
    sequence, t0_s, period_s = _header(block[0], block[1], block[2])
    return Frame(sequence, t0_s, period_s, channels, block[HEADER_LENGTH:].reshape(len(channels), n_samples))


def _header(sequence: float, t0_s: float, period_s: float) -> tuple[int, float, float]:
    """A frame's header as numbers: a whole sequence number >= 0, a finite time and period."""
    if not (math.isfinite(sequence) and sequence >= 0 and sequence == int(sequence)):
        msg = f'frame sequence number {sequence!r} is not a whole number >= 0'
        raise FrameError(msg)
    if not (math.isfinite(t0_s) and math.isfinite(period_s)):
        msg = f'frame time {t0_s!r} s or period {period_s!r} s is not a finite number'
        raise FrameError(msg)
    return int(sequence), float(t0_s), float(period_s)


def encode_into(msg: Any, frame: Frame, dimension_type: type) -> Any:
    """Fill a ``Float64MultiArray`` ``msg`` with ``frame``; ``dimension_type`` is ``MultiArrayDimension``."""
    n_channels, n_samples = frame.values.shape
    msg.layout.data_offset = HEADER_LENGTH
    msg.layout.dim = [
        dimension_type(label=','.join(frame.channels), size=n_channels, stride=n_channels * n_samples),
        dimension_type(label='sample', size=n_samples, stride=n_samples),
    ]
    block = np.empty(HEADER_LENGTH + n_channels * n_samples)
    block[0] = frame.sequence
    block[1] = frame.t0_s
    block[2] = frame.period_s
    block[HEADER_LENGTH:] = frame.values.ravel()
    msg.data = array.array('d', block.tobytes())  # much faster than assigning a numpy array
    return msg


def decode(msg: Any) -> Frame:
    """The frame held by a ``Float64MultiArray`` ``msg``."""
    dims = msg.layout.dim
    if msg.layout.data_offset != HEADER_LENGTH or len(dims) != 2 or dims[1].label != 'sample':
        msg_text = 'message is not a piezo_bench frame (expected data_offset 3 and dims [channels, sample])'
        raise FrameError(msg_text)
    n_channels, n_samples = int(dims[0].size), int(dims[1].size)
    data = np.asarray(msg.data, dtype=np.float64)
    if data.size != HEADER_LENGTH + n_channels * n_samples:
        msg_text = f'frame holds {data.size} values, layout says {HEADER_LENGTH + n_channels * n_samples}'
        raise FrameError(msg_text)
    channels = tuple(dims[0].label.split(',')) if n_channels else ()
    if len(channels) != n_channels:
        msg_text = f'frame names {len(channels)} channels, layout says {n_channels}'
        raise FrameError(msg_text)
    return _frame(data.copy(), channels, n_samples)


_CDR_HEADER = b'\x00\x01\x00\x00'  # CDR, little endian


def _pad(offset: int, alignment: int) -> int:
    return (-offset) % alignment


#: Serialized layouts seen so far (a process meets a handful: one per topic). A node handles
#: every frame of a topic with the same layout, so it is built and checked once, not per frame.
_ENCODED_LAYOUTS: dict[tuple[tuple[str, ...], int], bytes] = {}
_DECODED_LAYOUTS: dict[bytes, tuple[tuple[str, ...], int, int]] = {}
#: Layout length by channel-label length, as the parser found it (the other label is 'sample').
_LAYOUT_LENGTHS: dict[int, int] = {}
_LAYOUT_CACHE_SIZE = 64


def _encoded_layout(channels: tuple[str, ...], n_samples: int) -> bytes:
    """Everything of a serialized frame before its values: CDR header, layout, padding."""
    key = (channels, n_samples)
    prefix = _ENCODED_LAYOUTS.get(key)
    if prefix is not None:
        return prefix
    n_channels = len(channels)
    parts = [struct.pack('<I', 2)]
    offset = 4  # alignment counts from the end of the encapsulation header
    for label, size, stride in (
        (','.join(channels), n_channels, n_channels * n_samples),
        ('sample', n_samples, n_samples),
    ):
        text = label.encode() + b'\x00'
        chunk = struct.pack('<I', len(text)) + text
        chunk += b'\x00' * _pad(offset + len(chunk), 4)
        chunk += struct.pack('<II', size, stride)
        parts.append(chunk)
        offset += len(chunk)
    tail = struct.pack('<II', HEADER_LENGTH, HEADER_LENGTH + n_channels * n_samples)
    offset += len(tail)
    parts.append(tail + b'\x00' * _pad(offset, 8))
    prefix = _CDR_HEADER + b''.join(parts)
    if len(_ENCODED_LAYOUTS) < _LAYOUT_CACHE_SIZE:
        _ENCODED_LAYOUTS[key] = prefix
    return prefix


def encode_cdr(frame: Frame) -> bytes:
    """The serialized ``std_msgs/msg/Float64MultiArray`` of ``frame`` (as rclpy would make it)."""
    n_channels, n_samples = frame.values.shape
    if len(frame.channels) != n_channels:
        msg = f'frame names {len(frame.channels)} channels but holds {n_channels}'
        raise FrameError(msg)
    return (
        _encoded_layout(frame.channels, n_samples)
        + struct.pack('<3d', frame.sequence, frame.t0_s, frame.period_s)
        + np.ascontiguousarray(frame.values, dtype='<f8').tobytes()
    )


def _cdr_layout(raw: bytes | memoryview) -> tuple[memoryview, tuple[str, ...], int, int]:
    """Check a serialized frame's layout: its body, channel names, sample count, data offset."""
    data = memoryview(raw)
    if len(data) < 8 or bytes(data[:2]) != b'\x00\x01':
        msg = 'not a little-endian CDR message'
        raise FrameError(msg)
    body = data[4:]
    known = _known_layout(body)
    if known is not None:
        channels, n_samples, offset = known
        needed = offset + 8 * (HEADER_LENGTH + len(channels) * n_samples)
        if len(body) < needed:
            msg = f'frame is cut short: {len(body)} bytes, its layout needs {needed}'
            raise FrameError(msg)
        return body, channels, n_samples, offset
    try:
        (n_dims,) = struct.unpack_from('<I', body, 0)
        offset = 4
        dims = []
        for _ in range(n_dims):
            (length,) = struct.unpack_from('<I', body, offset)
            offset += 4
            label = bytes(body[offset : offset + length - 1]).decode()
            offset += length
            offset += _pad(offset, 4)
            size, stride = struct.unpack_from('<II', body, offset)
            offset += 8
            dims.append((label, size, stride))
        data_offset, count = struct.unpack_from('<II', body, offset)
        offset += 8
        offset += _pad(offset, 8)
    except (struct.error, UnicodeDecodeError) as exc:
        msg = f'malformed frame message ({exc})'
        raise FrameError(msg) from None
    if data_offset != HEADER_LENGTH or len(dims) != 2 or dims[1][0] != 'sample':
        msg = 'message is not a piezo_bench frame (expected data_offset 3 and dims [channels, sample])'
        raise FrameError(msg)
    n_channels, n_samples = dims[0][1], dims[1][1]
    if count != HEADER_LENGTH + n_channels * n_samples or len(body) < offset + 8 * count:
        msg = f'frame holds {count} values, layout says {HEADER_LENGTH + n_channels * n_samples}'
        raise FrameError(msg)
    channels = tuple(dims[0][0].split(',')) if n_channels else ()
    if len(channels) != n_channels:
        msg = f'frame names {len(channels)} channels, layout says {n_channels}'
        raise FrameError(msg)
    if len(_DECODED_LAYOUTS) < _LAYOUT_CACHE_SIZE:
        _DECODED_LAYOUTS[bytes(body[:offset])] = (channels, n_samples, offset)
        _LAYOUT_LENGTHS[struct.unpack_from('<I', body, 4)[0]] = offset
    return body, channels, n_samples, offset


def _known_layout(body: memoryview) -> tuple[tuple[str, ...], int, int] | None:
    """The layout of ``body`` if it is one already checked: found by its exact bytes."""
    if len(body) < 8:
        return None
    length = _LAYOUT_LENGTHS.get(struct.unpack_from('<I', body, 4)[0])  # by the first label's length
    return None if length is None else _DECODED_LAYOUTS.get(bytes(body[:length]))


def frame_header(raw: bytes | memoryview) -> tuple[int, float, float]:
    """``(sequence, t0_s, period_s)`` of a serialized frame, without decoding its samples."""
    body, _, _, offset = _cdr_layout(raw)
    return _header(*struct.unpack_from('<3d', body, offset))


@dataclass(frozen=True)
class FrameHeader:
    """What a serialized frame says of itself without its samples."""

    sequence: int
    t0_s: float
    period_s: float
    n_samples: int

    @property
    def end_s(self) -> float:
        """The sim time of its last sample [s]."""
        return self.t0_s + (self.n_samples - 1) * self.period_s


def frame_info(raw: bytes | memoryview) -> FrameHeader:
    """The header and sample count of a serialized frame, its layout checked, its samples not decoded."""
    body, _, n_samples, offset = _cdr_layout(raw)
    return FrameHeader(*_header(*struct.unpack_from('<3d', body, offset)), n_samples)


def decode_cdr(raw: bytes | memoryview) -> Frame:
    """The frame in a serialized ``std_msgs/msg/Float64MultiArray``."""
    body, channels, n_samples, offset = _cdr_layout(raw)
    count = HEADER_LENGTH + len(channels) * n_samples
    values = np.frombuffer(body, dtype='<f8', count=count, offset=offset).astype(np.float64)
    return _frame(values, channels, n_samples)


class FrameJoiner:
    """Collects frames of several topics and hands them over in sequence order, complete.

    ``on_complete(sequence, frames_by_topic)`` is called for 0, 1, 2, ... as soon as every
    topic has delivered that sequence number, whatever the arrival order.
    """

    def __init__(self, topics: tuple[str, ...], on_complete: Callable[[int, dict[str, Frame]], None]) -> None:
        self.topics = topics
        self._pending: dict[str, dict[int, Frame]] = {t: {} for t in topics}
        self._on_complete = on_complete
        self.next_sequence = 0

    def add(self, topic: str, frame: Frame) -> None:
        if frame.sequence < self.next_sequence:
            return  # a transient-local replay of a frame already handled
        self._pending[topic][frame.sequence] = frame
        while all(self.next_sequence in self._pending[t] for t in self.topics):
            seq = self.next_sequence
            frames = {t: self._pending[t].pop(seq) for t in self.topics}
            self.next_sequence += 1
            self._on_complete(seq, frames)

    @property
    def backlog(self) -> int:
        return max((len(p) for p in self._pending.values()), default=0)
