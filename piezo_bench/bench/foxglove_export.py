"""``piezo-bench export BAG --foxglove OUT.mcap``: a recorded run as the live view shows it.

Every frame topic of the bag becomes a channel of per-sample JSON messages with the live
view's schemas (`piezo_bench.foxglove_view`), logged at the samples' sim time, with the
hysteresis loop, the running efficiency and the final report beside them, into an MCAP
file that Foxglove (or Lichtblick) opens with ``config/foxglove_layout.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..bag import BagError, jazzy_typestore, open_reader, read_frame_topics
from ..contract import FRAME_TOPICS
from ..csvio import InputFileError, refuse_existing
from ..foxglove_view import (
    EFFICIENCY_CHANNEL,
    HYSTERESIS_CHANNEL,
    REPORT_CHANNEL,
    HysteresisLoop,
    decimation,
    efficiency_sample,
    foxglove_channel,
    samples,
    schemas,
)

__all__ = ['export_foxglove']


def export_foxglove(bag: Path, out: Path, display_rate_hz: float | None = None) -> dict[str, int]:
    """Write ``out``; the number of messages per channel. ``display_rate_hz``: None keeps every sample."""
    refuse_existing(out)
    frames = read_frame_topics(bag)
    topics = [t for t in FRAME_TOPICS if frames.get(t)]
    if not topics:
        msg = f'{bag}: records no frames of the bench ({", ".join(FRAME_TOPICS)})'
        raise BagError(msg)
    import foxglove

    context = foxglove.Context()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        writer = foxglove.open_mcap(str(out), context=context)
    except Exception as exc:  # OSError, or the SDK's own error for a file it cannot create
        msg = f'{out}: cannot write the MCAP file ({exc})'
        raise InputFileError(msg) from None
    channels = {name: foxglove_channel(name, context) for name in schemas(topics)}
    counts = dict.fromkeys(channels, 0)
    complete = False

    def log(name: str, log_time: int, message: bytes) -> None:
        channels[name].log(message, log_time=log_time)
        counts[name] += 1

    try:
        for topic in topics:
            for frame in frames[topic]:
                step = 1 if display_rate_hz is None else decimation(frame.period_s, display_rate_hz)
                for log_time, message in samples(frame, step):
                    log(topic, log_time, message)
        if HYSTERESIS_CHANNEL in channels:
            loop = HysteresisLoop()
            for voltage, current in zip(frames['/stack/voltage'], frames['/load/current'], strict=False):
                step = 1 if display_rate_hz is None else decimation(voltage.period_s, display_rate_hz)
                for log_time, message in samples(loop.add(voltage, current), step):
                    log(HYSTERESIS_CHANNEL, log_time, message)
        _export_efficiency(bag, log)
        complete = True
    finally:
        writer.close()
        if not complete:
            out.unlink(missing_ok=True)  # no half-written file that a second try would refuse
    return counts


def _export_efficiency(bag: Path, log: Any) -> None:
    """The running figures and the final report, as the bag recorded them."""
    reader = open_reader(bag)
    store = jazzy_typestore()
    last_ns = 0
    try:
        wanted = [c for c in reader.connections if c.topic in ('/efficiency', REPORT_CHANNEL)]
        for connection, stamp, raw in reader.messages(connections=wanted) if wanted else ():
            message = store.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == REPORT_CHANNEL:
                log(REPORT_CHANNEL, max(stamp, last_ns), message.data.encode())
                continue
            for status in message.status:
                sample = efficiency_sample({kv.key: kv.value for kv in status.values})
                if sample is not None:
                    last_ns = max(last_ns, sample[0])
                    log(EFFICIENCY_CHANNEL, *sample)
    except Exception as exc:  # a truncated storage file surfaces here, as in read_frame_topics
        msg = f'{bag}: cannot be read to the end ({exc})'
        raise BagError(msg) from exc
    finally:
        reader.close()
