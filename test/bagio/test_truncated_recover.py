"""A truncated (crashed) recording is refused with the recovery command, and `fan_ros bag recover` keeps
exactly the complete chunks, in a file both mcap and rosbags read."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.core.stats_file import NormStats

T0 = 1_700_000_000 * 10**9
DT = 10_000_000
ROOT = Path(__file__).resolve().parents[2]


def _messages(embodiment, i: int, rng):
    T = fan_typestore().types
    t = T0 + i * DT
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="")
    state = T["sensor_msgs/msg/JointState"](header=header, name=list(embodiment.names), position=rng.normal(size=14),
                                           velocity=np.zeros(0), effort=np.zeros(0))
    action = T["fan_ros_msgs/msg/HybridAction"](header=header, names=list(embodiment.names), values=rng.normal(size=14) * 0.05,
                                                normalized=False, stats_fingerprint="")
    return t, state, action


@pytest.fixture(scope="module")
def written(tmp_path_factory, embodiment):
    """A complete bag flushed every 100 (state, action) pairs; sizes and message counts at each flush."""
    path = tmp_path_factory.mktemp("trunc") / "complete.mcap"
    rng = np.random.default_rng(3)
    flushes: list[tuple[int, int]] = []  # (file size after the flush, messages written by then)
    with BagWriter(path, metadata={"kind": "calibration", "session": "trunc"}, flush_interval_s=3600.0) as w:
        flushes.append((path.stat().st_size, 0))
        for i in range(2000):
            t, state, action = _messages(embodiment, i, rng)
            w.write("joint_states", state, t)
            w.write("teleop/action", action, t + DT // 2)
            if (i + 1) % 100 == 0 and i + 1 < 2000:
                w.flush()
                flushes.append((path.stat().st_size, w.message_count))
    return path, flushes


@pytest.fixture(scope="module")
def truncated(written):
    path, flushes = written
    # cut in the middle of the chunk that follows the 9th flush: not at a chunk boundary
    (lo, kept), (hi, _) = flushes[9], flushes[10]
    cut = (lo + hi) // 2 + 7
    assert lo < cut < hi and cut not in {s for s, _ in flushes}
    copy = path.with_name("crashed.mcap")
    shutil.copyfile(path, copy)
    with open(copy, "r+b") as f:
        f.truncate(cut)
    return copy, kept


def test_truncated_bag_is_refused_with_the_recover_command(truncated, fan_ros_cli, tmp_path):
    bag, _ = truncated
    rc, out, err = fan_ros_cli("stats", "compute", bag, "-o", tmp_path / "s.json")
    assert rc == 2
    assert str(bag) in err and "fan_ros bag recover" in err and "truncated" in err
    assert "Traceback" not in err
    assert not (tmp_path / "s.json").exists()
    rc, out, err = fan_ros_cli("bag", "info", bag)
    assert rc == 2
    assert str(bag) in err and "fan_ros bag recover" in err


def test_recover_keeps_exactly_the_complete_chunks(truncated, written, fan_ros_cli, tmp_path, embodiment):
    bag, kept = truncated
    assert kept == 1800  # 9 flushes of 100 pairs
    out = tmp_path / "recovered.mcap"
    rc, stdout, err = fan_ros_cli("bag", "recover", bag, "-o", out)
    assert rc == 0, err
    assert f"recovered {kept} messages" in stdout

    # mcap's seeking reader (needs the summary and footer)
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == kept
        msgs = list(reader.iter_messages())
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert len(msgs) == kept
    assert meta["fan_ros"]["kind"] == "calibration"  # the recording's metadata survives recovery
    last = max(m.log_time for _, _, m in msgs)
    assert last == T0 + (kept // 2 - 1) * DT + DT // 2  # the last action written before the last flush

    # the very same messages as the complete file's first `kept`
    with open(written[0], "rb") as f:
        original = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()][:kept]
    assert sorted((c.topic, m.log_time, m.data) for _, c, m in msgs) == sorted(original)

    # rosbags reads it too, and decodes every message
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    with Reader(out) as r:
        assert r.message_count == kept
        assert sum(1 for _ in r.messages()) == kept
    with AnyReader([out], default_typestore=fan_typestore()) as r:
        states = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "joint_states"]
    assert len(states) == kept // 2
    assert list(states[0].name) == list(embodiment.names)

    # and the statistics work on it: recovered calibration -> FAN by default
    rc, stdout, err = fan_ros_cli("stats", "compute", out, "-o", tmp_path / "s.json")
    assert rc == 0, err
    stats = NormStats.load(tmp_path / "s.json")
    assert stats.action.count == kept // 2 and stats.state.count == kept // 2
    assert stats.protocol == "FAN"


def test_recover_refuses_an_existing_output(truncated, fan_ros_cli, tmp_path):
    bag, _ = truncated
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"keep me")
    rc, _, err = fan_ros_cli("bag", "recover", bag, "-o", out)
    assert rc == 2 and str(out) in err
    assert out.read_bytes() == b"keep me"


CHILD = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, {root!r})
    import numpy as np
    from fan_ros.bagio.typestore import fan_typestore
    from fan_ros.bagio.writer import BagWriter
    T = fan_typestore().types
    names = ["left_joint%d" % i for i in range(1, 7)] + ["left_gripper"] + ["right_joint%d" % i for i in range(1, 7)] + ["right_gripper"]
    side = os.open(sys.argv[2], os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    w = BagWriter(sys.argv[1], flush_interval_s=1.0)
    i = 0
    while True:
        t = time.time_ns()
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="")
        msg = T["sensor_msgs/msg/JointState"](header=header, name=names, position=np.full(14, float(i)),
                                              velocity=np.zeros(0), effort=np.zeros(0))
        w.write("joint_states", msg, t)
        i += 1
        os.write(side, b"%d %d\\n" % (i, t))  # reported only after the bag has the message
        time.sleep(0.01)
""")


def test_sigkill_loses_at_most_about_a_second(tmp_path, fan_ros_cli):
    bag, side = tmp_path / "live.mcap", tmp_path / "written.txt"
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(root=str(ROOT)))
    child = subprocess.Popen([sys.executable, str(script), str(bag), str(side)], stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while not (side.exists() and side.stat().st_size > 0):
            assert child.poll() is None, child.stderr.read().decode()
            assert time.monotonic() < deadline, "child never wrote"
            time.sleep(0.02)
        time.sleep(2.5)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    lines = side.read_text().split()
    reported_count, reported_last = int(lines[-2]), int(lines[-1])
    assert reported_count > 100  # about 100 Hz for 2.5 s

    rc, _, err = fan_ros_cli("bag", "info", bag)
    assert rc == 2 and "fan_ros bag recover" in err

    out = tmp_path / "recovered.mcap"
    rc, stdout, err = fan_ros_cli("bag", "recover", bag, "-o", out)
    assert rc == 0, err
    from mcap.reader import make_reader

    store = fan_typestore()
    with open(out, "rb") as f:
        recovered = [(m.log_time, store.deserialize_cdr(m.data, s.name).position[0]) for s, _, m in make_reader(f).iter_messages()]
    times = [t for t, _ in recovered]
    assert len(times) > 0
    lost_s = (reported_last - max(times)) / 1e9
    assert 0 <= lost_s <= 1.2, f"lost {lost_s:.3f} s of {reported_count} messages"
    # the recovered messages are a gap-free prefix of what was written
    assert [int(v) for _, v in recovered] == list(range(len(recovered)))
    assert len(recovered) <= reported_count


def test_flipped_bytes_in_a_chunk_are_an_error_not_numbers(tmp_path, fan_ros_cli, embodiment):
    """Bit rot: 8 bytes changed inside an uncompressed chunk once gave left_joint4 max 1234.5 and were accepted;
    the chunk CRC now refuses the bag, naming it and the recovery command."""
    import struct

    path = tmp_path / "rotted.mcap"
    rng = np.random.default_rng(5)
    with BagWriter(path, metadata={"kind": "calibration", "session": "rot"}, compression="none") as w:
        for i in range(300):
            t, state, action = _messages(embodiment, i, rng)
            w.write("joint_states", state, t)
            w.write("teleop/action", action, t + DT // 2)
    good = tmp_path / "good.json"
    rc, _, err = fan_ros_cli("stats", "compute", path, "-o", good)
    assert rc == 0, err
    data = bytearray(path.read_bytes())
    # one action value inside a chunk becomes 1234.5: the message still decodes, only the CRC can tell
    first = data.find(struct.pack("<d", NormStats.load(good).action.max[3]))
    assert first > 0
    data[first:first + 8] = struct.pack("<d", 1234.5)
    path.write_bytes(bytes(data))
    rc, _, err = fan_ros_cli("stats", "compute", path, "-o", tmp_path / "rotted.json")
    assert rc != 0 and str(path) in err and "damaged" in err and "Traceback" not in err, err
    assert not (tmp_path / "rotted.json").exists()


def test_broken_rosbag2_folders_and_directories_are_one_line_errors(tmp_path, fan_ros_cli):
    """What a crashed `ros2 bag record` leaves (metadata.yaml beside a truncated .mcap), bad YAML, and `bag
    recover` pointed at a folder: each a one-line error naming the folder (and the file to recover), no traceback."""
    crashed = tmp_path / "crashed_bag"
    crashed.mkdir()
    (crashed / "crashed_bag_0.mcap").write_bytes((ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap").read_bytes()[:3000])
    (crashed / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
                                           "  relative_file_paths: [crashed_bag_0.mcap]\n")
    bad_yaml = tmp_path / "bad_yaml"
    bad_yaml.mkdir()
    (bad_yaml / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    for argv, expected in (
        (("bag", "info", crashed), f"fan_ros bag recover {crashed / 'crashed_bag_0.mcap'}"),
        (("stats", "compute", crashed, "-o", tmp_path / "x.json"), "cannot read rosbag2 directory"),
        (("bag", "info", bad_yaml), "cannot read rosbag2 directory (Could not load YAML"),
        (("bag", "recover", crashed, "-o", tmp_path / "y.mcap"), "not an MCAP file; recover the file inside it"),
        (("bag", "recover", tmp_path / "bad_yaml", "-o", tmp_path / "z.mcap"), "not an MCAP file"),
    ):
        rc, _, err = fan_ros_cli(*argv)
        assert rc == 2 and expected in err and "Traceback" not in err, (argv, err)
        assert len(err.strip().splitlines()) == 1, err


def test_a_corrupted_zstd_chunk_is_a_one_line_error(tmp_path, fan_ros_cli):
    """Zeroed bytes inside a compressed chunk fail to decompress: that was a zstandard traceback."""
    bag = tmp_path / "corrupted.mcap"
    data = bytearray((ROOT / "bags" / "tasks" / "press_button.mcap").read_bytes())
    data[30_000:30_064] = bytes(64)  # inside the first chunk's zstd frame
    bag.write_bytes(bytes(data))
    rc, _, err = fan_ros_cli("stats", "compute", bag, "--force", "-o", tmp_path / "x.json")
    assert rc == 2 and "damaged MCAP file" in err and f"fan_ros bag recover {bag}" in err and "Traceback" not in err, err
