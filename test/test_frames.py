"""The frame encoding: our CDR writer/reader against rclpy's serializer (decoded, not raw bytes)."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_bench.frames import Frame, FrameError, decode, decode_cdr, encode_cdr, encode_into, frame_header

rclpy_serialization = pytest.importorskip('rclpy.serialization')
std_msgs = pytest.importorskip('std_msgs.msg')

CASES = [(('force_N',), 100), (('a_m', 'bb', 'ccc_x'), 37), (('x',), 1), (('road_height_m', 'road_rate_m_per_s'), 64)]


@pytest.mark.parametrize(('channels', 'n'), CASES)
def test_our_cdr_round_trips_through_rclpy(channels: tuple[str, ...], n: int) -> None:
    frame = Frame(5, 1.25, 1e-3, channels, np.random.default_rng(1).normal(size=(len(channels), n)))
    # ours -> rclpy's deserializer
    msg = rclpy_serialization.deserialize_message(encode_cdr(frame), std_msgs.Float64MultiArray)
    back = decode(msg)
    assert back.channels == channels
    assert (back.sequence, back.t0_s, back.period_s) == (5, 1.25, 1e-3)
    np.testing.assert_array_equal(back.values, frame.values)
    # rclpy's serializer -> ours
    raw = rclpy_serialization.serialize_message(
        encode_into(std_msgs.Float64MultiArray(), frame, std_msgs.MultiArrayDimension)
    )
    again = decode_cdr(raw)
    assert again.channels == channels
    np.testing.assert_array_equal(again.values, frame.values)


def test_foreign_messages_are_refused() -> None:
    msg = std_msgs.Float64MultiArray(data=[1.0, 2.0])
    with pytest.raises(FrameError, match='not a piezo_bench frame'):
        decode(msg)
    with pytest.raises(FrameError, match='not a piezo_bench frame'):
        decode_cdr(rclpy_serialization.serialize_message(msg))
    with pytest.raises(FrameError):
        decode_cdr(b'\x00\x01\x00\x00\x02')


def test_frame_accessors() -> None:
    frame = Frame.of(3, 0.3, 1e-3, force_N=np.arange(4.0), voltage_V=np.ones(4))
    np.testing.assert_allclose(frame.times(), 0.3 + 1e-3 * np.arange(4))
    with pytest.raises(FrameError, match='no channel'):
        frame.channel('current_A')


def test_the_header_of_a_serialized_frame_reads_without_its_samples() -> None:
    frame = Frame.of(42, 4.2, 1e-3, force_N=np.arange(100.0), voltage_V=np.ones(100))
    assert frame_header(encode_cdr(frame)) == (42, 4.2, 1e-3)
    msg = std_msgs.Float64MultiArray(data=[1.0, 2.0])
    with pytest.raises(FrameError, match='not a piezo_bench frame'):
        frame_header(rclpy_serialization.serialize_message(msg))


def test_a_layout_seen_before_is_still_checked_and_never_mistaken_for_another() -> None:
    # decoding caches each layout by its exact bytes: same-length labels stay apart, and a
    # frame cut short is refused even when its layout is known
    first = Frame.of(1, 0.1, 1e-3, ab=np.arange(5.0))
    second = Frame.of(2, 0.2, 1e-3, cd=np.arange(5.0) * 2.0)
    for _ in range(2):  # the second time from the cache
        assert decode_cdr(encode_cdr(first)).channels == ('ab',)
        back = decode_cdr(encode_cdr(second))
        assert back.channels == ('cd',)
        np.testing.assert_array_equal(back.values, second.values)
        with pytest.raises(FrameError, match=r'cut short|holds'):
            decode_cdr(encode_cdr(first)[:-8])
    assert frame_header(encode_cdr(second)) == (2, 0.2, 1e-3)
    with pytest.raises(FrameError, match='names 2 channels but holds 1'):
        encode_cdr(Frame(3, 0.3, 1e-3, ('a', 'b'), np.zeros((1, 4))))  # two names, one channel


def test_a_header_that_is_not_numbers_is_a_frame_error() -> None:
    """A NaN or fractional sequence number, or a non-finite time, is refused as a frame, not a crash."""
    good = Frame.of(3, 0.3, 1e-3, x=np.zeros(4))
    for sequence, t0 in ((float('nan'), 0.3), (2.5, 0.3), (-1.0, 0.3), (3.0, float('inf'))):
        raw = encode_cdr(Frame(sequence, t0, 1e-3, good.channels, good.values))  # type: ignore[arg-type]
        with pytest.raises(FrameError):
            decode_cdr(raw)
        with pytest.raises(FrameError):
            frame_header(raw)
    assert decode_cdr(encode_cdr(good)).sequence == 3
