"""fan_ros/bagio/reader.py in-process: `recover`, `decode`, rosbag2 directories and `BagInfo`'s totals.

The CLI tests (test_truncated_recover.py, test_foreign_bags.py) reach these through `fan_ros` subprocesses; these
call them directly, on MCAP files written here with BagWriter and rosbag2 folders written with rosbags, so that
a changed line of the reader fails a test in this process (what mutation testing can see).
"""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fan_ros.bagio.errors import BagError, MessageTypeError
from fan_ros.bagio.reader import RawMessage, bag_info, decode, read_messages, recover
from fan_ros.bagio.samples import BagSamples, TopicChoice, split_episodes
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter

T0 = 1_700_000_000 * 10**9
DT = 10_000_000
PAIRS = 300
FLUSH_EVERY = 50


def _header(t: int):
    T = fan_typestore().types
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="")


def _state(names, t: int, values):
    T = fan_typestore().types
    return T["sensor_msgs/msg/JointState"](header=_header(t), name=list(names), position=np.asarray(values, dtype=np.float64),
                                          velocity=np.zeros(0), effort=np.zeros(0))


@pytest.fixture(scope="module")
def written(tmp_path_factory, embodiment):
    """A complete bag: PAIRS (state, action) pairs, a chunk closed every FLUSH_EVERY pairs; (size, messages) per flush."""
    path = tmp_path_factory.mktemp("reader") / "complete.mcap"
    T = fan_typestore().types
    flushes: list[tuple[int, int]] = []
    with BagWriter(path, metadata={"kind": "calibration", "session": "reader", "n": 3}, flush_interval_s=3600.0) as w:
        flushes.append((path.stat().st_size, 0))
        for i in range(PAIRS):
            t = T0 + i * DT
            w.write("joint_states", _state(embodiment.names, t, np.full(14, float(i))), t)
            w.write("teleop/action", T["fan_ros_msgs/msg/HybridAction"](
                header=_header(t), names=list(embodiment.names), values=np.full(14, -float(i)), normalized=False,
                stats_fingerprint=""), t + DT // 2)
            if (i + 1) % FLUSH_EVERY == 0 and i + 1 < PAIRS:
                w.flush()
                flushes.append((path.stat().st_size, w.message_count))
    return path, flushes


def _content(path) -> list[tuple[str, str, int, bytes, str]]:
    return [(m.topic, m.typename, m.log_time_ns, m.data, m.schema) for m in read_messages(path)]


# -- recover --------------------------------------------------------------------------------------------------


def test_recover_of_a_complete_bag_rewrites_every_message_schema_and_metadata(written, tmp_path):
    bag, _ = written
    out = tmp_path / "copy.mcap"
    report = recover(bag, out)
    assert report.source == str(bag) and report.output == str(out)
    assert report.messages == 2 * PAIRS
    assert report.topics == {"joint_states": PAIRS, "teleop/action": PAIRS}
    assert report.last_log_time_ns == T0 + (PAIRS - 1) * DT + DT // 2
    assert report.stopped_by == "end of file"
    # the same messages (topic, type, time, bytes, schema text) in a complete file with a summary
    assert _content(out) == _content(bag)
    info = bag_info(out)
    assert info.kind == "calibration" and info.metadata["fan_ros"] == {"kind": "calibration", "session": "reader", "n": 3}
    assert {t: (i.typename, i.count) for t, i in info.topics.items()} == {
        "joint_states": ("sensor_msgs/msg/JointState", PAIRS), "teleop/action": ("fan_ros_msgs/msg/HybridAction", PAIRS)}
    with open(out, "rb") as f:  # sequence numbers, publish times and the ros2 profile are kept
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2" and reader.get_header().library == "fan_ros bag recover"
        seqs = [(c.topic, m.sequence, m.publish_time) for _, c, m in reader.iter_messages(topics=["joint_states"])]
    assert seqs == [("joint_states", i, T0 + i * DT) for i in range(PAIRS)]
    # recovering the recovered file changes nothing (its schemas and channels are registered once)
    again = recover(out, tmp_path / "again.mcap")
    assert again.messages == 2 * PAIRS and _content(tmp_path / "again.mcap") == _content(bag)


def test_recover_of_a_truncated_bag_keeps_exactly_the_complete_chunks(written, tmp_path):
    bag, flushes = written
    (lo, kept), (hi, _) = flushes[3], flushes[4]
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(bag.read_bytes()[: (lo + hi) // 2])  # cut inside the 4th chunk
    with pytest.raises(BagError, match="truncated"):
        list(read_messages(crashed))
    out = tmp_path / "recovered.mcap"
    report = recover(crashed, out)
    assert kept == 3 * FLUSH_EVERY * 2 and report.messages == kept
    assert report.topics == {"joint_states": kept // 2, "teleop/action": kept // 2}
    assert report.last_log_time_ns == T0 + (kept // 2 - 1) * DT + DT // 2
    assert report.stopped_by != "end of file" and report.stopped_by.split(":")[0].isidentifier()
    original = _content(bag)
    assert _content(out) == [m for m in original if m[2] < T0 + (kept // 2) * DT]
    assert bag_info(out).kind == "calibration"


def test_recover_refuses_what_it_cannot_recover_naming_the_file(written, tmp_path):
    bag, _ = written
    missing = tmp_path / "missing.mcap"
    with pytest.raises(BagError) as info:
        recover(missing, tmp_path / "a.mcap")
    assert str(info.value) == f"{missing}: not an MCAP file"
    folder = tmp_path / "folder"
    folder.mkdir()
    shutil.copyfile(bag, folder / "b.mcap")
    shutil.copyfile(bag, folder / "a.mcap")
    with pytest.raises(BagError) as info:
        recover(folder, tmp_path / "a.mcap")
    assert str(info.value) == f"{folder}: not an MCAP file; recover the file inside it, e.g. {folder / 'a.mcap'}"
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(BagError) as info:
        recover(bag, existing)
    assert str(info.value) == f"{existing}: exists already; choose another output path"
    assert existing.read_bytes() == b"keep me"
    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_bytes(b"hello, world")
    out = tmp_path / "out.mcap"
    with pytest.raises(BagError) as info:
        recover(not_mcap, out)
    assert str(info.value) == f"{not_mcap}: not an MCAP file (bad magic b'hello, w'); nothing to recover"
    assert not out.exists()  # refused before an output file is made
    nowhere = tmp_path / "no" / "such" / "dir" / "out.mcap"
    with pytest.raises(BagError) as info:
        recover(bag, nowhere)
    assert str(info.value) == f"{nowhere}: cannot create it (No such file or directory)"
    unreadable = tmp_path / "unreadable.mcap"
    unreadable.mkdir()  # is_file() is False: a folder without .mcap files
    with pytest.raises(BagError) as info:
        recover(unreadable, tmp_path / "u.mcap")
    assert str(info.value) == f"{unreadable}: not an MCAP file"


def test_recover_stops_at_a_damaged_chunk_and_keeps_the_chunks_before_it(written, tmp_path):
    bag, flushes = written
    data = bytearray(bag.read_bytes())
    lo, kept = flushes[2]
    hi = flushes[3][0]
    mid = (lo + hi) // 2
    data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])  # flipped bits inside the 3rd chunk
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    report = recover(damaged, tmp_path / "out.mcap")
    assert report.messages == kept == 2 * FLUSH_EVERY * 2
    assert report.stopped_by != "end of file" and ":" in report.stopped_by
    assert _content(tmp_path / "out.mcap") == _content(bag)[:kept]


# -- decode ---------------------------------------------------------------------------------------------------


def test_decode_returns_the_message_written(written, embodiment):
    bag, _ = written
    messages = list(read_messages(bag, ["joint_states"]))
    msg = decode(messages[7])
    assert list(msg.name) == list(embodiment.names)
    np.testing.assert_array_equal(msg.position, np.full(14, 7.0))
    assert msg.header.stamp.sec == (T0 + 7 * DT) // 10**9 and msg.header.stamp.nanosec == (T0 + 7 * DT) % 10**9


def test_decode_learns_a_foreign_type_from_its_schema():
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    text = "float64 x\nstring label\nint32[] counts\n"
    # a name no earlier call registered in the shared typestore (a forked test runner inherits its state)
    typename = f"reader_test_{uuid.uuid4().hex[:12]}/msg/Reading"
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(text, typename))
    data = bytes(store.serialize_cdr(store.types[typename](x=2.5, label="left", counts=np.array([3, 1], dtype=np.int32)), typename))
    msg = decode(RawMessage("/reading", typename, 5, data, text, "foreign.mcap"))
    assert msg.x == 2.5 and msg.label == "left" and list(msg.counts) == [3, 1]


def test_decode_errors_name_the_source_topic_type_and_time(written):
    with pytest.raises(MessageTypeError) as info:
        decode(RawMessage("/mystery", "nowhere_pkg/msg/Thing", 5, b"\x00\x01\x00\x00", "", "x.mcap"))
    assert str(info.value) == "x.mcap: topic /mystery has unknown type 'nowhere_pkg/msg/Thing' and no schema"
    bag, _ = written
    first = next(iter(read_messages(bag, ["joint_states"])))
    torn = first._replace(data=first.data[:20])
    with pytest.raises(MessageTypeError) as info:
        decode(torn)
    assert str(info.value).startswith(f"{bag}: cannot decode a sensor_msgs/msg/JointState on joint_states at t={T0} ns (")


# -- rosbag2 directories --------------------------------------------------------------------------------------


def _rosbag2(path: Path, embodiment, n: int = 20) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        act = writer.add_connection("/action", "std_msgs/msg/Float32MultiArray", typestore=store)
        for i in range(n):
            t = T0 + i * DT
            msg = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=""),
                name=list(embodiment.names), position=np.full(14, float(i)), velocity=np.zeros(0), effort=np.zeros(0))
            writer.write(js, t, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            arr = T["std_msgs/msg/Float32MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                                                      data=np.full(14, float(i), dtype=np.float32))
            writer.write(act, t + DT // 2, store.serialize_cdr(arr, "std_msgs/msg/Float32MultiArray"))
    return path


def test_rosbag2_directory_messages_info_and_topic_filter(tmp_path, embodiment):
    folder = _rosbag2(tmp_path / "rec", embodiment)
    messages = list(read_messages(folder))
    assert len(messages) == 40 and {m.source for m in messages} == {str(folder)}
    assert [(m.topic, m.log_time_ns) for m in messages[:3]] == [("/joint_states", T0), ("/action", T0 + DT // 2),
                                                                ("/joint_states", T0 + DT)]
    states = list(read_messages(folder, ["/joint_states"]))
    assert [m.log_time_ns for m in states] == [T0 + i * DT for i in range(20)]
    assert {m.typename for m in states} == {"sensor_msgs/msg/JointState"} and all(isinstance(m.data, bytes) for m in states)
    assert "float64[] position" in states[0].schema
    np.testing.assert_array_equal(decode(states[4]).position, np.full(14, 4.0))
    assert list(read_messages(folder, ["/nothing"])) == []
    info = bag_info(folder)
    assert {t: (i.typename, i.count) for t, i in info.topics.items()} == {
        "/joint_states": ("sensor_msgs/msg/JointState", 20), "/action": ("std_msgs/msg/Float32MultiArray", 20)}
    # rosbags' end time is one past the last message's (an MCAP file's summary gives the last message's)
    assert info.start_ns == T0 and info.end_ns == T0 + 19 * DT + DT // 2 + 1
    assert info.files == [str(folder / "rec.mcap")] and info.path == str(folder)
    assert info.message_count == 40 and info.duration_s == (19 * DT + DT // 2 + 1) / 1e9
    assert info.kind == "unknown"


def test_broken_rosbag2_directories_name_the_folder_cause_and_file_to_recover(tmp_path, embodiment):
    good = _rosbag2(tmp_path / "good", embodiment)
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    (crashed / "crashed_0.mcap").write_bytes((good / "good.mcap").read_bytes()[:600])
    (crashed / "metadata.yaml").write_text((good / "metadata.yaml").read_text().replace("good.mcap", "crashed_0.mcap"))
    hint = f"; if the recording crashed, recover its storage file: fan_ros bag recover {crashed / 'crashed_0.mcap'} -o RECOVERED.mcap"
    for attempt in (lambda: list(read_messages(crashed)), lambda: bag_info(crashed)):
        with pytest.raises(BagError) as info:
            attempt()
        text = str(info.value)
        assert text.startswith(f"{crashed}: cannot read rosbag2 directory (") and text.endswith(hint), text
        assert "\n" not in text
    bad_yaml = tmp_path / "bad_yaml"
    bad_yaml.mkdir()
    (bad_yaml / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n  version: 5\n")
    for attempt in (lambda: list(read_messages(bad_yaml)), lambda: bag_info(bad_yaml)):
        with pytest.raises(BagError) as info:
            attempt()
        text = str(info.value)
        assert text.startswith(f"{bad_yaml}: cannot read rosbag2 directory (Could not load YAML") and text.endswith(")"), text
        assert "\n" not in text and "  " not in text and "recover" not in text  # one line, no storage file to name


# -- BagInfo --------------------------------------------------------------------------------------------------


def test_bag_info_totals_of_a_bag_and_of_an_empty_bag(written, tmp_path):
    bag, _ = written
    info = bag_info(bag)
    assert info.message_count == 2 * PAIRS
    assert info.duration_s == ((PAIRS - 1) * DT + DT // 2) / 1e9
    assert info.start_ns == T0 and info.end_ns == T0 + (PAIRS - 1) * DT + DT // 2
    empty = tmp_path / "empty.mcap"
    with BagWriter(empty, metadata={"kind": "deployment"}):
        pass
    info = bag_info(empty)
    assert info.message_count == 0 and info.duration_s == 0.0 and info.start_ns is None and info.end_ns is None
    assert info.kind == "deployment" and info.topics == {}


# -- samples.split_episodes -----------------------------------------------------------------------------------


def test_split_episodes_gives_each_episode_its_actions_and_states():
    actions = np.arange(6 * 14, dtype=np.float64).reshape(6, 14)
    action_times = np.array([10, 20, 30, 40, 50, 60], dtype=np.int64)
    state_times = np.array([5, 15, 25, 35, 45, 55, 65], dtype=np.int64)
    states = np.repeat(state_times[:, None].astype(np.float64), 14, axis=1)
    choice = TopicChoice(("a",), ("s",), False)
    samples = BagSamples("x.mcap", actions, action_times, states, state_times, choice,
                         episode_starts=np.array([0, 2, 5], dtype=np.int64))
    episodes = list(split_episodes(samples))
    assert [len(a) for a, _ in episodes] == [2, 3, 1]
    np.testing.assert_array_equal(episodes[1][0], actions[2:5])
    # states before the first action belong to the first episode; each episode's up to the next one's first action
    assert [s[:, 0].tolist() for _, s in episodes] == [[5, 15, 25], [35, 45, 55], [65]]
    whole = list(split_episodes(BagSamples("x.mcap", actions, action_times, states, state_times, choice)))
    assert len(whole) == 1 and len(whole[0][0]) == 6 and whole[0][1][:, 0].tolist() == state_times.tolist()


# -- what the mutation run's survivors showed untested ---------------------------------------------------------


def _raw_mcap(path: Path) -> Path:
    """An MCAP file BagWriter never makes: a schemaless channel with channel metadata, a topic on two channels, a
    channel without messages, and log times out of file order."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        a = w.register_channel("/a", "cdr", sid, {"offered_qos_profiles": "depth: 10"})
        a2 = w.register_channel("/a", "cdr", sid, {})
        bare = w.register_channel("/bare", "cdr", 0, {"note": "no schema"})
        w.register_channel("/silent", "cdr", sid, {})
        for i, (channel, t) in enumerate([(a, 30), (bare, 10), (a2, 20), (a, 5)]):
            w.add_message(channel, t, bytes([i]) * 4, t, i)
        w.finish()
    return path


def test_an_unusual_mcap_file_reads_recovers_and_counts_per_topic(tmp_path):
    bag = _raw_mcap(tmp_path / "raw.mcap")
    ordered = [(m.topic, m.typename, m.log_time_ns, m.schema) for m in read_messages(bag)]
    assert ordered == [("/a", "std_msgs/msg/String", 5, "string data\n"), ("/bare", "", 10, ""),
                       ("/a", "std_msgs/msg/String", 20, "string data\n"), ("/a", "std_msgs/msg/String", 30, "string data\n")]
    assert sorted(m.log_time_ns for m in read_messages(bag, ordered=False)) == [5, 10, 20, 30]
    info = bag_info(bag)
    assert {t: (i.typename, i.count) for t, i in info.topics.items()} == {
        "/a": ("std_msgs/msg/String", 3), "/bare": ("", 1), "/silent": ("std_msgs/msg/String", 0)}
    assert info.path == str(bag) and info.files == [str(bag)] and (info.start_ns, info.end_ns) == (5, 30)
    out = tmp_path / "out.mcap"
    report = recover(bag, out)
    assert report.messages == 4 and report.topics == {"/a": 3, "/bare": 1} and report.last_log_time_ns == 30
    with open(out, "rb") as f:
        reader = make_reader(f)
        channels = {(c.topic, tuple(sorted(c.metadata.items())), c.schema_id != 0)
                    for c in reader.get_summary().channels.values()}
    assert channels == {("/a", (("offered_qos_profiles", "depth: 10"),), True), ("/a", (), True),
                        ("/bare", (("note", "no schema"),), False)}
    assert [(m.topic, m.log_time_ns, m.data) for m in read_messages(out)] == [
        (m.topic, m.log_time_ns, m.data) for m in read_messages(bag)]


def test_recovered_files_are_zstd_compressed_and_stop_reasons_name_the_exception(written, tmp_path):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    bag, flushes = written
    out = tmp_path / "out.mcap"
    recover(bag, out)
    with open(out, "rb") as f:
        assert {r.compression for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)} == {"zstd"}
    # the reason names the exception class, and its message where it has one
    head = tmp_path / "head.mcap"
    head.write_bytes(bag.read_bytes()[: (flushes[1][0] + flushes[2][0]) // 2])  # cut inside a chunk
    assert recover(head, tmp_path / "r1.mcap").stopped_by == "EndOfFile"
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(bag.read_bytes()[:40])  # inside the header record's length-prefixed strings
    assert recover(torn, tmp_path / "r2.mcap").stopped_by == "error: unpack requires a buffer of 8 bytes"


def test_flipped_bits_in_an_uncompressed_chunk_fail_its_crc(tmp_path, embodiment):
    bag = tmp_path / "plain.mcap"
    with BagWriter(bag, compression="none", flush_interval_s=3600.0) as w:
        for i in range(60):
            t = T0 + i * DT
            w.write("joint_states", _state(embodiment.names, t, np.full(14, 1.25)), t)
            if i == 29:
                w.flush()
    data = bytearray(bag.read_bytes())
    marker = np.full(14, 1.25).tobytes()
    second = data.find(marker, len(data) // 2)  # a payload in the second chunk, which only its CRC protects
    assert second > 0
    data[second] ^= 0x01
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(BagError) as info:
        list(read_messages(damaged))
    text = str(info.value)
    assert text.startswith(f"{damaged}: damaged MCAP file (") and text.endswith(
        f"); try: fan_ros bag recover {damaged} -o RECOVERED.mcap"), text
    report = recover(damaged, tmp_path / "out.mcap")
    assert report.messages == 30 and report.stopped_by != "end of file"


def test_check_complete_and_bag_files_errors_name_the_path(tmp_path):
    from fan_ros.bagio.errors import TruncatedBagError
    from fan_ros.bagio.reader import MCAP_MAGIC, bag_files, check_complete

    minimal = tmp_path / "minimal.mcap"
    minimal.write_bytes(MCAP_MAGIC * 2)
    check_complete(minimal)  # both magics, nothing else: complete as far as this check goes
    short = tmp_path / "short.mcap"
    short.write_bytes(MCAP_MAGIC + b"\x00" * 7)
    with pytest.raises(TruncatedBagError) as info:
        check_complete(short)
    assert f"{short}: truncated MCAP file (no footer; only 15 bytes)" in str(info.value)
    text = tmp_path / "notes.mcap"
    text.write_bytes(b"not a bag at all")
    with pytest.raises(BagError) as info:
        check_complete(text)
    assert str(info.value) == f"{text}: not an MCAP file (bad magic b'not a ba')"
    with pytest.raises(BagError) as info:
        bag_files([tmp_path / "gone"])
    assert str(info.value) == f"{tmp_path / 'gone'}: no such file or directory"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagError) as info:
        bag_files([empty])
    assert str(info.value) == f"{empty}: no .mcap files or rosbag2 directories inside"
    with pytest.raises(BagError) as info:
        bag_info(empty)
    assert str(info.value) == f"{empty}: a folder without a metadata.yaml file, so neither an .mcap file nor a rosbag2 directory"
    assert bag_files([minimal]) == [minimal]
    tree = tmp_path / "tree"
    (tree / "rec").mkdir(parents=True)
    (tree / "rec" / "metadata.yaml").write_text("x: 1\n")
    (tree / "rec" / "rec_0.mcap").write_bytes(b"")
    (tree / "loose.mcap").write_bytes(b"")
    assert bag_files([tree]) == [tree / "loose.mcap", tree / "rec"]
    only_rosbag2 = tmp_path / "only"
    (only_rosbag2 / "rec").mkdir(parents=True)
    (only_rosbag2 / "rec" / "metadata.yaml").write_text("x: 1\n")
    assert bag_files([only_rosbag2]) == [only_rosbag2 / "rec"]


def test_decode_names_a_schema_it_cannot_parse():
    with pytest.raises(MessageTypeError) as info:
        decode(RawMessage("/x", "bad_schema_pkg/msg/Broken", 1, b"\x00\x01\x00\x00", "float64[[ x\n", "bad.mcap"))
    assert str(info.value).startswith("bad.mcap: cannot parse the embedded schema of bad_schema_pkg/msg/Broken: ")


def test_bag_info_names_a_damaged_footer_or_summary_and_the_recover_command(tmp_path):
    import struct

    from mcap.writer import Writer

    from fan_ros.bagio.reader import MCAP_MAGIC

    bag = _raw_mcap(tmp_path / "raw.mcap")
    hint = "; try: fan_ros bag recover {} -o RECOVERED.mcap"
    data = bytearray(bag.read_bytes())
    footer = len(data) - len(MCAP_MAGIC) - 29  # opcode, length, summary start, summary offset start, crc
    assert data[footer] == 0x02
    for summary_start, cause in ((len(data) * 10, "EndOfFile"), (2**62, "its footer or summary points outside the file")):
        struct.pack_into("<Q", data, footer + 9, summary_start)
        broken = tmp_path / f"footer_{summary_start}.mcap"
        broken.write_bytes(bytes(data))
        with pytest.raises(BagError) as info:
            bag_info(broken)
        assert str(info.value) == f"{broken}: damaged MCAP file ({cause})" + hint.format(broken)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(MCAP_MAGIC + b"\x00" * 200 + MCAP_MAGIC)
    with pytest.raises(BagError) as info:
        bag_info(garbage)
    assert str(info.value) == (f"{garbage}: damaged MCAP file (unknown (opcode 0) record has length 950347762607425792 "
                               "that exceeds limit 4294967296)" + hint.format(garbage))
    no_stats = tmp_path / "no_stats.mcap"
    with open(no_stats, "wb") as f:
        w = Writer(f, use_statistics=False)
        w.start(profile="ros2", library="test")
        w.finish()
    with pytest.raises(BagError) as info:
        bag_info(no_stats)
    assert str(info.value) == (f"{no_stats}: MCAP file has no summary section; rewrite it with: "
                               f"fan_ros bag recover {no_stats} -o OUT.mcap")
    unclosed = tmp_path / "unclosed.mcap"
    unclosed.write_bytes(bag.read_bytes()[:-4])
    with pytest.raises(BagError) as info:
        bag_info(unclosed)
    assert f"{unclosed}: truncated MCAP file (no footer; {len(data) - 4} bytes, no closing magic)" in str(info.value)
    missing = tmp_path / "missing.mcap"
    with pytest.raises(BagError) as info:
        list(read_messages(missing))
    assert str(info.value) == f"{missing}: neither an .mcap file nor a rosbag2 directory"


def test_unordered_reading_keeps_file_order_and_a_rosbag2_folder_is_one_bag(tmp_path, embodiment):
    from fan_ros.bagio.reader import bag_files

    bag = _raw_mcap(tmp_path / "raw.mcap")
    assert [m.log_time_ns for m in read_messages(bag, ordered=False)] == [30, 10, 20, 5]
    folder = _rosbag2(tmp_path / "rec", embodiment, n=2)
    assert bag_files([folder, bag]) == [folder, bag]
    assert {t: i.topic for t, i in bag_info(folder).topics.items()} == {"/joint_states": "/joint_states", "/action": "/action"}
