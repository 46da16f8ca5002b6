"""The topic contract: every topic of the bench, what it carries, how it is delivered, who talks.

This module is the one place that says it. The nodes create their publishers and
subscriptions from it, the runner derives the frames a recorder must credit, the recorder
its topics and their QoS, ``export`` its columns, the player what it can replay, and the
README's topic table is held to it by a test. An outside node (a harvester of one's own)
codes against it too. No ROS import: QoS is described here as numbers
(`QosSpec`), which ``nodes.qos`` turns into rclpy profiles and the recorder into rosbags'.

Frames (``Float64MultiArray``, see `piezo_bench.frames`) carry named channels whose names
end in their SI unit (``force_N``); `Channel.unit` says the unit in words for viewers and
tables.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

__all__ = [
    'DEFAULT_RECORDED',
    'EXPORT_COLUMNS',
    'FRAME_TOPICS',
    'LAW_RUN_KEY',
    'REPLAYABLE',
    'SOURCE_NODES',
    'TOPICS',
    'Channel',
    'QosClass',
    'QosSpec',
    'Topic',
    'frame_topics_of',
    'inputs_of',
    'markdown_table',
    'parse_law',
    'ports_of',
    'qos_spec',
    'split_law',
]

#: How a topic is delivered. ``frame``: every frame of the run, reliable, kept for a late
#: reader (transient-local, at least twice the credit window); ``latched``: one message,
#: kept for a late reader; ``event``: reliable, not kept (the runner's plumbing); ``stream``:
#: reliable, not kept, ROS's default depth of 10 (``/clock``, ``/efficiency``); ``viewer``: a
#: reader's best-effort, volatile subscription to frames (the live view), which no writer
#: waits for nor keeps history for.
QosClass = Literal['frame', 'latched', 'event', 'stream', 'viewer']


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as numbers: KEEP_LAST ``depth``, reliable, transient-local or volatile."""

    depth: int
    transient_local: bool
    reliable: bool = True


def qos_spec(qos: QosClass, window: int) -> QosSpec:
    """The profile of a QoS class; ``window``: the credit window in frames."""
    if qos == 'frame':
        return QosSpec(depth=max(2 * window, 8), transient_local=True)
    if qos == 'latched':
        return QosSpec(depth=1, transient_local=True)
    if qos == 'event':
        return QosSpec(depth=64, transient_local=False)
    if qos == 'viewer':
        return QosSpec(depth=64, transient_local=False, reliable=False)
    return QosSpec(depth=10, transient_local=False)


@dataclass(frozen=True)
class Channel:
    """One signal of a frame: its name (unit suffix included), unit, and `export` column if any."""

    name: str
    unit: str
    export: str = ''  # the column ``piezo-bench export`` writes it as ('' = not exported)


@dataclass(frozen=True)
class Topic:
    """One topic: name, message type, QoS class, channels (frames only), publishers and readers."""

    name: str
    msg_type: str
    qos: QosClass
    meaning: str
    publishers: tuple[str, ...]
    readers: tuple[str, ...]
    channels: tuple[Channel, ...] = ()
    circuit_only: bool = False  # published only when an interface circuit is on the leads

    @property
    def is_frame(self) -> bool:
        """Carries a frame for every sequence number of the run."""
        return self.qos == 'frame'

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)


#: The nodes that own sim time and emit the frames everything else follows.
SOURCE_NODES = ('road_generator', 'utm', 'player')
_EVERY_NODE = ('road_generator', 'utm', 'player', 'quarter_car', 'transducer', 'harvester', 'daq')
_ALL = (*_EVERY_NODE, 'efficiency_monitor', 'recorder', 'live_view')
_MULTI = 'std_msgs/msg/Float64MultiArray'

_TOPIC_LIST = (
    Topic(
        '/road/height',
        _MULTI,
        'frame',
        "road profile x0 and its rate x0' (slope of the piecewise-linear profile)",
        ('road_generator', 'player'),
        ('quarter_car', 'recorder'),
        (Channel('road_height_m', 'm', 'road_height'), Channel('road_rate_m_per_s', 'm/s')),
    ),
    Topic(
        '/stack/force',
        _MULTI,
        'frame',
        "force on the stack F: the UTM's (read by the transducer), or on a road the strut force as the "
        "transducer's step closed it (published by the transducer)",
        ('utm', 'player', 'transducer'),
        ('transducer', 'daq', 'recorder', 'live_view'),
        (Channel('force_N', 'N', 'force'),),
    ),
    Topic(
        '/strut/drive',
        _MULTI,
        'frame',
        "the strut's blocked force F_b = k2 (x1 - x2) + b2 (x1' - x2'): its force on a stack held at x = 0",
        ('quarter_car',),
        ('transducer', 'recorder'),
        (Channel('blocked_force_N', 'N'),),
    ),
    Topic(
        '/strut/law',
        _MULTI,
        'latched',
        "the strut's side of the stack's port: spring k2 and damper b2 in series with it (one sample)",
        ('quarter_car',),
        ('transducer', 'recorder'),
        (Channel('stiffness_n_per_m', 'N/m'), Channel('damping_n_s_per_m', 'N s/m')),
    ),
    Topic(
        '/stack/motion',
        _MULTI,
        'frame',
        "stack compression x, its rate x', and the residual force f_r = T v_t - (T^2/C) x",
        ('transducer',),
        ('quarter_car', 'daq', 'recorder', 'live_view'),
        (
            Channel('displacement_m', 'm', 'displacement'),
            Channel('velocity_m_per_s', 'm/s', 'velocity'),
            Channel('residual_force_N', 'N'),
        ),
    ),
    Topic(
        '/stack/law',
        _MULTI,
        'latched',
        "the stack's mechanical port law m, b, k + T^2/C (one sample)",
        ('transducer',),
        ('quarter_car', 'recorder'),
        (Channel('mass_kg', 'kg'), Channel('damping_n_s_per_m', 'N s/m'), Channel('stiffness_n_per_m', 'N/m')),
    ),
    Topic(
        '/stack/voltage',
        _MULTI,
        'frame',
        'terminal voltage v_p',
        ('transducer',),
        ('harvester', 'daq', 'recorder', 'live_view'),
        (Channel('voltage_V', 'V', 'voltage'),),
    ),
    Topic(
        '/stack/energy',
        _MULTI,
        'frame',
        "exact energy of each step into / out of the stack, its stored energy, and F x'",
        ('transducer',),
        ('efficiency_monitor', 'recorder'),
        (
            Channel('mechanical_J', 'J'),
            Channel('electrical_J', 'J'),
            Channel('damping_J', 'J'),
            Channel('hysteresis_J', 'J'),
            Channel('stored_J', 'J'),
            Channel('p_mec_W', 'W'),
        ),
    ),
    Topic(
        '/load/current',
        _MULTI,
        'frame',
        'load current i_p, harvested power and energy',
        ('harvester',),
        ('transducer', 'daq', 'efficiency_monitor', 'recorder', 'live_view'),
        (Channel('current_A', 'A', 'current'), Channel('power_W', 'W'), Channel('energy_J', 'J')),
    ),
    Topic(
        '/car/state',
        _MULTI,
        'frame',
        'quarter car displacements x1, x2 (published when recorded: publish_car_state)',
        ('quarter_car',),
        ('recorder',),
        (Channel('unsprung_displacement_m', 'm'), Channel('sprung_displacement_m', 'm')),
    ),
    Topic(
        '/daq/measured',
        _MULTI,
        'frame',
        'the signals as the DAQ measures them (16-bit ADC, Butterworth on force and velocity)',
        ('daq',),
        ('efficiency_monitor', 'recorder'),
        (
            Channel('force_N', 'N', 'measured_force'),
            Channel('displacement_m', 'm', 'measured_displacement'),
            Channel('velocity_m_per_s', 'm/s', 'measured_velocity'),
            Channel('voltage_V', 'V', 'measured_voltage'),
            Channel('current_A', 'A', 'measured_current'),
            Channel('sense_voltage_V', 'V'),
        ),
    ),
    Topic(
        '/stack/circuit',
        _MULTI,
        'frame',
        "the interface circuit's state as the stack's step closed it: port current, mode (0 off, 1 / 2 "
        'the bridge conducting with v_p > 0 / < 0, 3 / 4 the ring, 5-8 the parallel ring with the bridge '
        'conducting: core.circuits.MODE_NAMES), i_L, V_s, and the exact energy of each step into the DC load, '
        'the diodes and the switch',
        ('transducer',),
        ('harvester', 'recorder'),
        (
            Channel('current_A', 'A'),
            Channel('mode', '-'),
            Channel('inductor_current_A', 'A'),
            Channel('storage_voltage_V', 'V'),
            Channel('dc_load_J', 'J'),
            Channel('diodes_J', 'J'),
            Channel('switch_J', 'J'),
            Channel('sensor_wakes', '-'),
        ),
        circuit_only=True,
    ),
    Topic(
        '/harvester/storage',
        _MULTI,
        'frame',
        'storage voltage and energy, and the energy so far into the DC load, the diodes and the switch',
        ('harvester',),
        ('efficiency_monitor', 'recorder', 'live_view'),
        (
            Channel('storage_voltage_V', 'V', 'storage_voltage'),
            Channel('storage_J', 'J', 'storage_energy'),
            Channel('dc_load_J', 'J', 'dc_load_energy'),
            Channel('diodes_J', 'J'),
            Channel('switch_J', 'J'),
            Channel('inductor_current_A', 'A'),
            Channel('sensor_wakes', '-'),
        ),
        circuit_only=True,
    ),
    Topic(
        '/load/law',
        'std_msgs/msg/String',
        'latched',
        "the harvesting circuit's port law, JSON: circuit name and parameters (SI); the resistor's is "
        "i_p = v_p / resistance_ohm; a harvester the bench started adds its run's token as `run`",
        ('harvester',),
        ('transducer', 'efficiency_monitor', 'recorder'),
    ),
    Topic(
        '/efficiency',
        'diagnostic_msgs/msg/DiagnosticArray',
        'stream',
        'running P_ele, P_mec,in, P_mec,net and eta_NP',
        ('efficiency_monitor',),
        ('recorder', 'live_view'),
    ),
    Topic(
        '/efficiency/report',
        'std_msgs/msg/String',
        'latched',
        'the final report, JSON',
        ('efficiency_monitor',),
        ('runner', 'recorder', 'live_view'),
    ),
    Topic(
        '/bench/config',
        'std_msgs/msg/String',
        'latched',
        "the run's configuration, JSON (also the bag's custom_data)",
        ('runner',),
        ('recorder',),
    ),
    Topic(
        '/bench/start',
        'std_msgs/msg/Bool',
        'latched',
        "the runner's go signal",
        ('runner',),
        (*SOURCE_NODES, 'recorder'),
    ),
    Topic(
        '/bench/end',
        'std_msgs/msg/UInt64',
        'latched',
        'the number of frames of the run, from the source after its last frame',
        SOURCE_NODES,
        ('efficiency_monitor', 'recorder'),
    ),
    Topic(
        '/bench/credit',
        'diagnostic_msgs/msg/KeyValue',
        'event',
        'a sink has finished frame N: key = node, value = N',
        ('efficiency_monitor', 'recorder'),
        SOURCE_NODES,
    ),
    Topic(
        '/bench/heartbeat',
        'diagnostic_msgs/msg/KeyValue',
        'event',
        'node liveness: key = node, value = "ready last_seq"',
        _ALL,
        ('runner',),
    ),
    Topic(
        '/clock',
        'rosgraph_msgs/msg/Clock',
        'stream',
        'sim time, from the source (at most every clock_period_s of wall time)',
        SOURCE_NODES,
        _ALL,  # every node runs on sim time (use_sim_time)
    ),
)

#: Every topic of the bench by name, in the order of the table above.
TOPICS: dict[str, Topic] = {t.name: t for t in _TOPIC_LIST}

#: Topics that carry a frame for every sequence number (``/stack/law`` is one latched sample).
FRAME_TOPICS = tuple(name for name, t in TOPICS.items() if t.is_frame)

#: What a recorder takes by default: everything but the runner's plumbing.
DEFAULT_RECORDED = tuple(name for name, t in TOPICS.items() if t.qos != 'event')

#: The source topics a bench can be driven from (by the player, in a replay).
REPLAYABLE = tuple(name for name, t in TOPICS.items() if t.is_frame and 'player' in t.publishers)

#: What ``piezo-bench export`` writes: column name -> (topic, channel).
EXPORT_COLUMNS: dict[str, tuple[str, str]] = {
    c.export: (t.name, c.name) for t in TOPICS.values() for c in t.channels if c.export
}


def frame_topics_of(nodes: tuple[str, ...] | list[str], circuit: bool = False) -> tuple[str, ...]:
    """The frame topics that ``nodes`` publish (what a recorder of their bench must credit);
    ``circuit``: an interface circuit is on the leads (its topics are published)."""
    return tuple(
        name
        for name in FRAME_TOPICS
        if any(n in TOPICS[name].publishers for n in nodes) and (circuit or not TOPICS[name].circuit_only)
    )


def ports_of(node: str, bench: tuple[str, ...] | list[str]) -> tuple[set[str], set[str]]:
    """The topics ``node`` publishes and reads in a bench of the nodes ``bench``.

    A frame topic the contract lets a node both publish and read is read where another node
    of the bench publishes it, and published where none does: the transducer reads the UTM's
    `/stack/force`, and on a road publishes the strut force there itself.
    """
    others = [n for n in bench if n != node]
    published, read = set(), set()
    for topic in TOPICS.values():
        either = topic.is_frame and node in topic.publishers and node in topic.readers
        fed = any(n in topic.publishers for n in others)
        if node in topic.publishers and not (either and fed):
            published.add(topic.name)
        if node in topic.readers and not (either and not fed):
            read.add(topic.name)
    return published, read


def inputs_of(node: str, circuit: bool = False) -> tuple[str, ...]:
    """The frame topics ``node`` reads (``circuit``: with an interface circuit on the leads)."""
    return tuple(
        name for name in FRAME_TOPICS if node in TOPICS[name].readers and (circuit or not TOPICS[name].circuit_only)
    )


#: The key of a ``/load/law`` that names the bench run of the harvester that announced it:
#: the runner gives each run a token (the nodes' ``run`` parameter), so that a node left over
#: from another run, or another bench on the same ROS domain, is refused by name instead of
#: closing this run's port with its law. A law without it (a node the bench did not start)
#: is taken from anyone.
LAW_RUN_KEY = 'run'


def split_law(law: dict[str, object]) -> tuple[dict[str, object], str | None]:
    """A parsed law as (the circuit's law, the token of the run that announced it or None)."""
    circuit = dict(law)
    run = circuit.pop(LAW_RUN_KEY, None)
    return circuit, None if run is None else str(run)


def parse_law(text: str) -> dict[str, object]:
    """The circuit law of ``/load/law`` (JSON) as a dict with at least ``circuit``; else ValueError."""
    try:
        law = json.loads(text)
    except ValueError as exc:
        msg = f'/load/law is not JSON: {exc}'
        raise ValueError(msg) from exc
    if not isinstance(law, dict) or not isinstance(law.get('circuit'), str):
        msg = f'/load/law must be a JSON object with a "circuit" name, got {text[:80]!r}'
        raise ValueError(msg)
    return law


def markdown_table() -> str:
    """The README's topic table, made from this module (a test holds the README to it)."""
    rows = [
        '| topic | type | QoS | published by → read by | channels [unit] / content |',
        '|---|---|---|---|---|',
    ]
    for t in TOPICS.values():
        channels = ', '.join(f'`{c.name}` [{c.unit}]' for c in t.channels)
        content = f'{channels}: {t.meaning}' if channels else t.meaning
        talk = f'{", ".join(t.publishers)} → {", ".join(t.readers)}'
        rows.append(f'| `{t.name}` | {t.msg_type.replace("/msg/", "/")} | {t.qos} | {talk} | {content} |')
    return '\n'.join(rows)
