"""fan_ros.bagio.writer.BagWriter and fan_ros.bagio.typestore in-process: what a recording's file holds (profile,
library, schemas, channels, sequences, publish times, metadata), its defaults (about a second at risk, fsync, no
overwriting), its refusals, and the CDR trimming every recorder relies on (the mutation run's survivors:
bench/results/mutants.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.serde import SerdeError

from conftest import ROOT
from fan_ros.bagio.errors import BagError
from fan_ros.bagio.typestore import MAX_TRAILING_BYTES, deserialize_cdr, exact_cdr, fan_typestore, msg_specs_dir
from fan_ros.bagio.writer import METADATA_NAME, BagWriter

STRING = "std_msgs/msg/String"


def string_msg(text: str):
    return fan_typestore().types[STRING](data=text)


def test_the_defaults_are_the_crash_promise(tmp_path):
    with BagWriter(tmp_path / "a.mcap") as writer:
        assert writer.flush_interval_s == 1.0 and writer.fsync is True  # at most about a second lost, on disk
        assert writer.message_count == 0 and writer.closed is False
    assert writer.closed is True
    writer.close()  # twice: nothing happens
    with pytest.raises(BagError, match=rf"^{tmp_path}/a\.mcap: exists already; refusing to overwrite a recording$"):
        BagWriter(tmp_path / "a.mcap")
    BagWriter(tmp_path / "a.mcap", overwrite=True).close()


def test_what_the_file_holds(tmp_path):
    path = tmp_path / "deep" / "er" / "b.mcap"  # missing folders are made
    with BagWriter(path, metadata={"kind": "test", "n": 3, "tags": ["a", "b"]}) as writer:
        writer.write("/chatter", string_msg("one"), 100)
        writer.write("/chatter", string_msg("two"), 200, publish_time_ns=150)
        writer.write("/other", string_msg("three"), 300)
        writer.add_metadata("extra", {"x": 1.5})
        assert writer.message_count == 3
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert (header.profile, header.library) == ("ros2", "fan_ros")
        messages = [(c.topic, c.message_encoding, s.name, s.encoding, m.log_time, m.publish_time, m.sequence)
                    for s, c, m in reader.iter_messages()]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert messages == [("/chatter", "cdr", STRING, "ros2msg", 100, 100, 0),  # publish time defaults to log time
                        ("/chatter", "cdr", STRING, "ros2msg", 200, 150, 1),  # a sequence per channel
                        ("/other", "cdr", STRING, "ros2msg", 300, 300, 0)]
    assert metadata[METADATA_NAME] == {"kind": "test", "n": "3", "tags": json.dumps(["a", "b"])}  # strings as-is
    assert metadata["extra"] == {"x": "1.5"}


def test_refusals_name_the_file_and_the_cause(tmp_path):
    with pytest.raises(BagError, match=r"unknown compression 'bz2'; use one of \['lz4', 'none', 'zstd'\]$"):
        BagWriter(tmp_path / "c.mcap", compression="bz2")
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(BagError, match=rf"^{tmp_path}/a_file/d\.mcap: cannot create \("):
        BagWriter(tmp_path / "a_file" / "d.mcap")  # a file where the folder should be
    writer = BagWriter(tmp_path / "e.mcap")
    writer.close()
    with pytest.raises(BagError, match=rf"^{tmp_path}/e\.mcap: writer is closed$"):
        writer.write("/chatter", string_msg("late"), 1)


def test_a_flush_interval_of_zero_closes_a_chunk_with_every_message(tmp_path):
    """What a kill -9 leaves: the file on disk already holds every message written, before any close."""
    from fan_ros.bagio.reader import recover

    path = tmp_path / "live.mcap"
    writer = BagWriter(path, flush_interval_s=0.0)
    for i in range(3):
        writer.write("/chatter", string_msg(str(i)), 10 + i)
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(path.read_bytes())  # the file as it is now, without a footer
    assert recover(crashed, tmp_path / "back.mcap").messages == 3
    writer.close()
    slow = BagWriter(tmp_path / "slow.mcap", flush_interval_s=3600.0)
    size = (tmp_path / "slow.mcap").stat().st_size
    slow.write("/chatter", string_msg("held"), 1)
    assert (tmp_path / "slow.mcap").stat().st_size == size  # still in the open chunk
    slow.close()


def test_msg_specs_are_the_repository_s():
    assert msg_specs_dir() == ROOT / "msg_specs" and (msg_specs_dir() / "msg" / "HybridAction.msg").is_file()


def joint_state_cdr(little_endian: bool = True) -> bytes:
    store = fan_typestore()
    T = store.types
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id=""),
        name=["a"], position=np.array([0.5]), velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=little_endian))


@pytest.mark.parametrize("little_endian", [True, False])
def test_exact_cdr_trims_what_rclpy_leaves_and_keeps_exact_data_as_it_is(little_endian):
    exact = joint_state_cdr(little_endian)
    assert exact_cdr(exact, "sensor_msgs/msg/JointState") is exact  # unchanged, not a copy
    padded = exact + bytes(6)
    assert exact_cdr(padded, "sensor_msgs/msg/JointState") == exact
    assert exact_cdr(b"\x00\x01\x00", "sensor_msgs/msg/JointState") == b"\x00\x01\x00"  # too short to hold a header
    assert exact_cdr(padded, "unknown_msgs/msg/Thing") is padded


def test_deserialize_accepts_up_to_the_trailing_limit_and_no_more():
    store = fan_typestore()
    exact = joint_state_cdr()
    at_limit = deserialize_cdr(store, exact + bytes(MAX_TRAILING_BYTES), "sensor_msgs/msg/JointState")
    assert list(at_limit.position) == [0.5]
    with pytest.raises(SerdeError, match="size mismatch"):
        deserialize_cdr(store, exact + bytes(MAX_TRAILING_BYTES + 1), "sensor_msgs/msg/JointState")
    big = joint_state_cdr(little_endian=False)
    assert list(deserialize_cdr(store, big + bytes(4), "sensor_msgs/msg/JointState").position) == [0.5]
