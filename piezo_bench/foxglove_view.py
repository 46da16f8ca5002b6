"""What a viewer sees of the bench: per-sample JSON messages with named channels and units.

A bench frame holds 100 samples of several signals; Foxglove (or Lichtblick) plots a
message field against time. So each frame topic becomes one channel of per-sample JSON
messages, ``{"sim_time_s": t, "force_N": F, ...}``, logged at the sample's sim time, with a
JSON schema made from the topic contract (each channel's unit as its description). Two
channels are made here from the frames: ``/view/hysteresis`` (terminal voltage against the
charge that left the stack, ``q_p = integral of i_p``: the loop of MODEL.md section 1) and
``/view/efficiency`` (the running figures of ``/efficiency`` as numbers); the final report
goes out once on ``/efficiency/report``.

Samples are decimated to ``display_rate_hz`` per second of sim time (default 50: a plot
of a 60 s run keeps 3000 points per signal; the 1 kHz frames stay whole in the bench and
the bag). The live view and ``export --foxglove`` use the same schemas and the same
decimation, so a recorded run opens like a live one. No ROS import.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .contract import TOPICS
from .frames import Frame

FloatArray = NDArray[np.float64]

__all__ = [
    'CIRCUIT_TOPICS',
    'DEFAULT_DISPLAY_RATE_HZ',
    'DEFAULT_TOPICS',
    'EFFICIENCY_CHANNEL',
    'HYSTERESIS_CHANNEL',
    'REPORT_CHANNEL',
    'HysteresisLoop',
    'decimation',
    'display_count',
    'efficiency_sample',
    'foxglove_channel',
    'json_schema',
    'sample_count',
    'samples',
    'schema_json',
    'schemas',
]

DEFAULT_DISPLAY_RATE_HZ = 50.0
#: What the shipped layout plots: force, stroke, voltage, current (and from them the loop).
DEFAULT_TOPICS = ('/stack/force', '/stack/motion', '/stack/voltage', '/load/current')
#: What the live view adds with an interface circuit on the leads (the runner passes it on).
CIRCUIT_TOPICS = ('/harvester/storage',)
HYSTERESIS_CHANNEL = '/view/hysteresis'
EFFICIENCY_CHANNEL = '/view/efficiency'
REPORT_CHANNEL = '/efficiency/report'
_EFFICIENCY_FIELDS = {
    'P_ele_W': 'W',
    'P_mec_in_W': 'W',
    'P_mec_net_W': 'W',
    'eta_NP': '1',
}


def _object_schema(title: str, fields: dict[str, str]) -> dict[str, Any]:
    properties: dict[str, Any] = {'sim_time_s': {'type': 'number', 'description': 's'}}
    properties.update({name: {'type': 'number', 'description': unit} for name, unit in fields.items()})
    return {'title': title, 'type': 'object', 'properties': properties, 'required': list(properties)}


def json_schema(channel: str) -> dict[str, Any]:
    """The JSON schema of a view channel: a frame topic's, or one of the derived ones."""
    if channel == HYSTERESIS_CHANNEL:
        return _object_schema('piezo_bench hysteresis loop', {'voltage_V': 'V', 'charge_C': 'C'})
    if channel == EFFICIENCY_CHANNEL:
        return _object_schema('piezo_bench running efficiency', _EFFICIENCY_FIELDS)
    if channel == REPORT_CHANNEL:
        return {'title': 'piezo_bench final report', 'type': 'object'}
    topic = TOPICS[channel]
    return _object_schema(f'piezo_bench {channel}', {c.name: c.unit for c in topic.channels})


def schemas(topics: tuple[str, ...] | list[str]) -> dict[str, dict[str, Any]]:
    """Every view channel for ``topics``: the frame topics, the loop (when voltage and
    current are among them), the running efficiency and the report."""
    unknown = [t for t in topics if t not in TOPICS or not TOPICS[t].is_frame]
    if unknown:
        msg = f'not frame topics of the bench: {", ".join(unknown)}'
        raise ValueError(msg)
    channels = {t: json_schema(t) for t in topics}
    if '/stack/voltage' in topics and '/load/current' in topics:
        channels[HYSTERESIS_CHANNEL] = json_schema(HYSTERESIS_CHANNEL)
    channels[EFFICIENCY_CHANNEL] = json_schema(EFFICIENCY_CHANNEL)
    channels[REPORT_CHANNEL] = json_schema(REPORT_CHANNEL)
    return channels


def decimation(period_s: float, display_rate_hz: float) -> int:
    """Every how many samples one is shown."""
    return max(1, round(1.0 / (period_s * display_rate_hz)))


def _number(value: float) -> str:
    return repr(value) if math.isfinite(value) else 'null'  # JSON has no NaN


def sample_count(frame: Frame, step: int) -> int:
    """How many messages `samples` makes of ``frame`` at ``step``."""
    return display_count(frame.t0_s, frame.period_s, frame.n_samples, step)


def display_count(t0_s: float, period_s: float, n_samples: int, step: int) -> int:
    """How many messages `samples` makes at ``step`` of a frame of ``n_samples`` from ``t0_s``
    (from its header: the live view decides before it decodes)."""
    return len(range(_first_index(t0_s, period_s, step), n_samples, step))


def _first_index(t0_s: float, period_s: float, step: int) -> int:
    first = round(t0_s / period_s) if period_s > 0 else 0
    return (-first) % step


def samples(frame: Frame, step: int, limit: int | None = None) -> list[tuple[int, bytes]]:
    """``(log_time_ns, JSON message)`` of every ``step``-th sample of the run (by its index in
    the run, so that frames of any length keep one grid), the first ``limit`` of them if given.
    The JSON is made here, a sample in one string: a live view of a run 70x faster than real
    time makes thousands a second."""
    start = _first_index(frame.t0_s, frame.period_s, step)
    stop = frame.n_samples if limit is None else min(frame.n_samples, start + limit * step)
    keys = [f'"{name}":' for name in frame.channels]
    columns = frame.values[:, start:stop:step].tolist()
    out = []
    for j, i in enumerate(range(start, stop, step)):
        t = frame.t0_s + i * frame.period_s
        fields = ','.join(key + _number(column[j]) for key, column in zip(keys, columns, strict=True))
        out.append((round(t * 1e9), f'{{"sim_time_s":{_number(t)},{fields}}}'.encode()))
    return out


class HysteresisLoop:
    """Voltage against the charge that left the stack, ``q_p = integral of i_p dt`` (trapezoid)."""

    def __init__(self) -> None:
        self.charge_c = 0.0
        self._last_current: float | None = None

    def add(self, voltage: Frame, current: Frame) -> Frame:
        """The loop's frame (``voltage_V``, ``charge_C``) of one pair of frames of the same sequence
        number; frames must come in order (a lost one offsets the charge from there on)."""
        return self.frame(voltage, self.charge(current))

    def charge(self, current: Frame) -> FloatArray:
        """Advance the integral by one frame of current; its charge at each sample [C]."""
        i = current.channel('current_A')
        if i.size == 0:
            return np.zeros(0)
        previous = i[0] if self._last_current is None else self._last_current
        charge = self.charge_c + np.cumsum(0.5 * (np.concatenate([[previous], i[:-1]]) + i) * current.period_s)
        self.charge_c, self._last_current = float(charge[-1]), float(i[-1])
        return np.asarray(charge, dtype=np.float64)

    @staticmethod
    def frame(voltage: Frame, charge: FloatArray) -> Frame:
        """The loop's frame of a voltage frame and the charge `charge` gave for its sequence."""
        values = np.vstack([voltage.channel('voltage_V'), charge]) if charge.size else np.zeros((2, 0))
        return Frame(voltage.sequence, voltage.t0_s, voltage.period_s, ('voltage_V', 'charge_C'), values)


def efficiency_sample(values: dict[str, str]) -> tuple[int, bytes] | None:
    """The running figures of one ``/efficiency`` status (its key/value strings) as JSON numbers."""
    try:
        t = float(values['sim_time_s'])
        message = {'sim_time_s': t}
        message.update({name: float(values[name]) for name in _EFFICIENCY_FIELDS})
    except (KeyError, ValueError):
        return None
    if not all(math.isfinite(v) for v in message.values()):
        return None  # no mechanical input yet: eta_NP is not a number
    return round(t * 1e9), json.dumps(message).encode()


def schema_json(channel: str) -> bytes:
    """The schema as the bytes a Foxglove channel carries."""
    return json.dumps(json_schema(channel)).encode()


def foxglove_channel(name: str, context: Any = None) -> Any:
    """A foxglove SDK channel of JSON messages for the view channel ``name`` (imports the SDK)."""
    import foxglove

    schema = foxglove.Schema(name=name.strip('/').replace('/', '.'), encoding='jsonschema', data=schema_json(name))
    return foxglove.Channel(name, schema=schema, message_encoding='json', context=context)
