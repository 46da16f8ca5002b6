"""Bag I/O, in one place: a rosbag2 writer that never loses what it has closed, and a reader.

`SplitBagWriter` writes a rosbag2 bag (version 9, MCAP by default, sqlite3 on request) as a
series of split files. Each split is written by its own ``rosbags`` writer in a hidden
folder; when it is closed its storage file moves into the bag and ``metadata.yaml`` is
rewritten atomically to list every closed split. A process killed outright therefore
leaves a readable bag with everything up to the last closed split; a clean close (SIGINT,
SIGTERM, or an exception in the recorder) closes the open split too.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from .contract import EXPORT_COLUMNS, TOPICS

if TYPE_CHECKING:  # rosbags loads on first use: the CLI's start-up does not pay for it
    from rosbags.interfaces import Qos
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.typesys.store import Typestore

__all__ = [
    'STORAGES',
    'BagError',
    'SplitBagWriter',
    'export_columns',
    'jazzy_typestore',
    'json_in_rosbags_writer',
    'open_reader',
    'read_frame_topics',
]

STORAGES = ('mcap', 'sqlite3')


@cache
def jazzy_typestore() -> Typestore:
    """The Jazzy message definitions (common_interfaces), for writing and decoding."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagError(ValueError):
    """A bag is missing, unreadable, truncated or not one of this bench's; names the path."""


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list[Qos]
    qos_metadata: list[dict[str, Any]]  # the v9 metadata form, dumped once


_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)


class _JsonSafeDump:
    """Stands in for ruamel's ``YAML(typ='safe')`` where rosbags' Writer only dumps with it.

    rosbags dumps each connection's QoS and each split's metadata with pure-Python ruamel,
    ~0.15 s of CPU per split of a bench bag, while the recorder must keep up with the
    frames. JSON is YAML (a subset every reader here parses into the same values: rosbags,
    rosbag2's yaml-cpp, PyYAML), and json's C encoder writes it in microseconds. Readers
    compare QoS as parsed values, so only speed changes (a test reads the bag back with
    plain rosbags).
    """

    def __init__(self, typ: str = 'safe') -> None:
        assert typ == 'safe'
        self.default_flow_style = False

    def dump(self, data: Any, stream: Any) -> None:
        stream.write(json.dumps(data))


@contextmanager
def json_in_rosbags_writer() -> Iterator[None]:
    """The adapter: inside the block, rosbags' Writer dumps its YAML with `_JsonSafeDump`.

    rosbags offers no hook for its dumper: ``rosbags.rosbag2.writer`` builds a ruamel
    ``YAML(typ='safe')`` from its module global ``YAML`` in ``add_connection`` and ``close``,
    so the adapter swaps that global for the block and puts it back after, even on error
    (the recorder is single-threaded). A rosbags without that global gets no swap and
    writes its own YAML, slower; ``test_bag_adapter`` fails loudly on such an upgrade.
    """
    import rosbags.rosbag2.writer as writer_module

    original = getattr(writer_module, 'YAML', None)
    if original is None:
        yield
        return
    writer_module.YAML = _JsonSafeDump  # type: ignore[misc,assignment]
    try:
        yield
    finally:
        writer_module.YAML = original  # type: ignore[misc]


@dataclass
class SplitBagWriter:
    """Write a rosbag2 bag in bounded split files; see the module docstring."""

    path: Path
    storage: str = 'mcap'
    custom_data: dict[str, str] = field(default_factory=dict)
    _topics: dict[str, _Topic] = field(default_factory=dict)
    _writer: Writer | None = None
    _connections: dict[str, Any] = field(default_factory=dict)
    _split_index: int = 0
    _closed_splits: list[dict[str, Any]] = field(default_factory=list)
    _messages_in_split: int = 0
    _closed: bool = False

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.storage not in STORAGES:
            msg = f'storage must be mcap or sqlite3, got {self.storage!r}'
            raise BagError(msg)
        if self.path.exists():
            msg = f'{self.path}: exists already; not overwriting a bag'
            raise BagError(msg)
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            msg = f'{self.path}: cannot create the bag folder ({exc.strerror or exc})'
            raise BagError(msg) from None

    def add_topic(self, name: str, msgtype: str, qos: list[Qos]) -> None:
        if msgtype not in jazzy_typestore().types:
            msg = f'unknown message type {msgtype!r} for {name}'
            raise BagError(msg)
        from rosbags.rosbag2.metadata import dump_qos_v9

        self._topics[name] = _Topic(name, msgtype, qos, list(dump_qos_v9(qos)))

    def set_custom_data(self, key: str, value: str) -> None:
        self.custom_data[key] = value
        if self._writer is not None:
            self._writer.set_custom_data(key, value)

    def write(self, topic: str, timestamp_ns: int, raw: bytes | memoryview) -> None:
        if self._closed:
            msg = f'{self.path}: bag is closed'
            raise BagError(msg)
        if self._writer is None:
            self._open_split()
        assert self._writer is not None
        connection = self._connections.get(topic)
        if connection is None:
            spec = self._topics[topic]
            # the QoS must be the split's own too: rosbags matches a storage file's channels
            # against metadata.yaml, QoS included
            with json_in_rosbags_writer():
                connection = self._writer.add_connection(
                    spec.name, spec.msgtype, typestore=jazzy_typestore(), offered_qos_profiles=spec.qos
                )
            self._connections[topic] = connection
        self._writer.write(connection, int(timestamp_ns), raw)
        self._messages_in_split += 1

    def split(self) -> None:
        """Close the open split (its messages are safe from now on); the next write opens one."""
        if self._writer is None or self._messages_in_split == 0:
            return
        self._close_split()

    def close(self) -> None:
        """Close the open split and finish the bag. Idempotent."""
        if self._closed:
            return
        if self._writer is not None:
            self._close_split(final=True)
        else:
            self._write_metadata(final=True)  # an empty bag is valid too
        self._closed = True

    # ---------------------------------------------------------------------------------------
    def _split_dir(self) -> Path:
        return self.path / f'.split_{self._split_index:04d}'

    def _open_split(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self._split_dir(), version=9, storage_plugin=plugin)
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._connections = {}
        self._messages_in_split = 0

    def _close_split(self, final: bool = False) -> None:
        assert self._writer is not None
        with json_in_rosbags_writer():
            self._writer.close()
        self._writer = None
        folder = self._split_dir()
        # written by _JsonSafeDump: JSON
        info = json.loads((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        (file_name,) = info['relative_file_paths']
        target = f'{self.path.name}_{self._split_index}{Path(file_name).suffix}'
        os.replace(folder / file_name, self.path / target)
        shutil.rmtree(folder)
        info['relative_file_paths'] = [target]
        for entry in info.get('files', []):
            entry['path'] = target
        self._closed_splits.append(info)
        self._split_index += 1
        self._write_metadata(final)

    def _write_metadata(self, final: bool = False) -> None:
        """Rewrite ``metadata.yaml`` atomically to list every closed split.

        While recording it is written as JSON (which is YAML, in microseconds: the recorder
        must keep up with the frames); the ``final`` one, as the bag closes, in block style.
        """
        splits = self._closed_splits
        topics: dict[str, dict[str, Any]] = {}
        for info in splits:
            for item in info['topics_with_message_count']:
                name = item['topic_metadata']['name']
                if name in topics:
                    topics[name]['message_count'] += item['message_count']
                else:
                    meta = dict(item['topic_metadata'])
                    if name in self._topics:
                        meta['offered_qos_profiles'] = self._topics[name].qos_metadata
                    topics[name] = {'message_count': item['message_count'], 'topic_metadata': meta}
        for name, spec in self._topics.items():  # topics that got no message yet still appear
            if name not in topics:
                topics[name] = {
                    'message_count': 0,
                    'topic_metadata': {
                        'name': name,
                        'type': spec.msgtype,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': spec.qos_metadata,
                        'type_description_hash': jazzy_typestore().hash_rihs01(spec.msgtype),
                    },
                }
        starts = [i['starting_time']['nanoseconds_since_epoch'] for i in splits if i['message_count']]
        ends = [
            i['starting_time']['nanoseconds_since_epoch'] + i['duration']['nanoseconds']
            for i in splits
            if i['message_count']
        ]
        start = min(starts) if starts else 0
        metadata = {
            'rosbag2_bagfile_information': {
                'version': 9,
                'storage_identifier': self.storage,
                'relative_file_paths': [p for i in splits for p in i['relative_file_paths']],
                'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': sum(i['message_count'] for i in splits),
                'topics_with_message_count': list(topics.values()),
                'compression_format': '',
                'compression_mode': '',
                'files': [f for i in splits for f in i.get('files', [])],
                'custom_data': dict(self.custom_data),
                'ros_distro': 'jazzy',
            }
        }
        tmp = self.path / '.metadata.yaml.tmp'
        text = yaml.dump(metadata, Dumper=_YAML_DUMPER, sort_keys=False) if final else json.dumps(metadata)
        tmp.write_text(text)
        os.replace(tmp, self.path / 'metadata.yaml')


def open_reader(path: str | Path) -> Reader:
    """An open ``rosbags`` reader for the bag at ``path``, or a `BagError` naming the problem."""
    bag = Path(path)
    if not bag.exists():
        msg = f'{bag}: no such bag'
        raise BagError(msg)
    if not (bag / 'metadata.yaml').is_file():
        msg = f'{bag}: not a rosbag2 bag (no metadata.yaml)'
        raise BagError(msg)
    from rosbags.rosbag2 import Reader

    try:
        reader = Reader(bag)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors and OS/YAML ones
        msg = f'{bag}: cannot be read as a rosbag2 bag ({exc})'
        raise BagError(msg) from exc
    return reader


def read_frame_topics(path: str | Path, topics: set[str] | None = None) -> dict[str, list[Any]]:
    """Every frame of the bag's frame topics (or of ``topics``), in sequence order.

    Raises `BagError` for a missing, unreadable or foreign bag, and for a topic whose frames
    are not the consecutive sequence 0, 1, 2, ... (a torn recording).
    """
    from .frames import FrameError, decode_cdr

    reader = open_reader(path)
    frames: dict[str, list[Any]] = {}
    try:
        wanted = [
            c
            for c in reader.connections
            if c.msgtype == 'std_msgs/msg/Float64MultiArray' and (topics is None or c.topic in topics)
        ]
        if not wanted:
            return {}  # rosbags reads every connection when given none
        for connection, _, raw in reader.messages(connections=wanted):
            try:
                frame = decode_cdr(raw)
            except FrameError as exc:
                msg = f'{path}: topic {connection.topic} does not hold piezo_bench frames ({exc})'
                raise BagError(msg) from None
            frames.setdefault(connection.topic, []).append(frame)
    except BagError:
        raise
    except Exception as exc:  # a truncated storage file surfaces here
        msg = f'{path}: cannot be read to the end ({exc})'
        raise BagError(msg) from exc
    finally:
        reader.close()
    for topic, items in frames.items():
        if topic in TOPICS and not TOPICS[topic].is_frame:  # /stack/law, /strut/law: one latched sample
            continue
        items.sort(key=lambda f: f.sequence)
        for expected, frame in enumerate(items):
            if frame.sequence != expected:
                msg = f'{path}: {topic} jumps from frame {expected - 1} to {frame.sequence}: the bag is torn'
                raise BagError(msg)
    return frames


def export_columns(path: str | Path) -> dict[str, Any]:
    """One wide table of a bag: ``time_s`` plus every `EXPORT_COLUMNS` column it recorded (SI)."""
    import numpy as np

    frames = read_frame_topics(path, {topic for topic, _ in EXPORT_COLUMNS.values()})
    present = {name: spec for name, spec in EXPORT_COLUMNS.items() if spec[0] in frames}
    if not present:
        msg = f'{path}: records none of the bench signals ({", ".join(sorted(EXPORT_COLUMNS))})'
        raise BagError(msg)
    # a bag cut short (a crash) ends on a split boundary; keep the frames every topic has
    count = min(len(frames[topic]) for topic, _ in present.values())
    first_topic = next(iter(present.values()))[0]
    time_s = np.concatenate([f.times() for f in frames[first_topic][:count]])
    table: dict[str, Any] = {'time_s': time_s}
    for name, (topic, channel) in present.items():
        if channel in frames[topic][0].channels:  # an imported measurement may lack some
            table[name] = np.concatenate([f.channel(channel) for f in frames[topic][:count]])
    return table
