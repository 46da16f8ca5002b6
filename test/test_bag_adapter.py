"""The rosbags adapter of `piezo_bench.bag`: JSON metadata while recording, rosbags left as it was."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from piezo_bench.bag import SplitBagWriter, json_in_rosbags_writer, open_reader


def test_rosbags_still_has_the_dumper_the_adapter_swaps() -> None:
    """Fails on a rosbags upgrade that no longer builds its YAML dumper from the module global:
    the adapter would then change nothing and splits would cost ~10 ms again (bag.py)."""
    import rosbags.rosbag2.writer as writer_module

    assert hasattr(writer_module, 'YAML')


def test_the_adapter_puts_rosbags_back_even_after_an_error() -> None:
    import rosbags.rosbag2.writer as writer_module

    original = writer_module.YAML
    with json_in_rosbags_writer():
        assert writer_module.YAML is not original
    assert writer_module.YAML is original
    with pytest.raises(RuntimeError), json_in_rosbags_writer():
        raise RuntimeError
    assert writer_module.YAML is original


def test_a_split_bag_written_through_the_adapter_reads_back_with_plain_rosbags(tmp_path: Path) -> None:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    from piezo_bench.bag import jazzy_typestore

    forever = QosTime(sec=2147483647, nsec=4294967295)
    qos = [
        Qos(
            QosHistory.KEEP_LAST,
            16,
            QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL,
            forever,
            forever,
            QosLiveliness.AUTOMATIC,
            forever,
            avoid_ros_namespace_conventions=False,
        )
    ]
    store = jazzy_typestore()
    message = store.types['std_msgs/msg/Float64'](data=2.5)
    raw = store.serialize_cdr(message, 'std_msgs/msg/Float64')
    bag = SplitBagWriter(tmp_path / 'bag')
    bag.add_topic('/x', 'std_msgs/msg/Float64', qos)
    for k in range(6):
        bag.write('/x', k * 1_000_000, raw)
        if k % 2 == 1:
            bag.split()
    bag.close()
    metadata = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(metadata['relative_file_paths']) == 3
    reader = open_reader(tmp_path / 'bag')
    try:
        (connection,) = reader.connections
        assert connection.ext.offered_qos_profiles == qos
        data = [store.deserialize_cdr(r, connection.msgtype).data for _, _, r in reader.messages()]
    finally:
        reader.close()
    assert data == [2.5] * 6
