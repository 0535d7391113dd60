"""Each way a chunk of an MCAP file can be damaged gets its own error from the chunk-speed reader
(fan_ros/bagio/chunks.py), naming the file, the chunk's byte offset, what is wrong, and the recovery command;
and what the reader hands its caller besides the messages: the next chunk's release key for log-time reading,
and a file gone between planning and reading."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fan_ros.bagio.chunks import chunk_plan, iter_chunks
from fan_ros.bagio.errors import BagError
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter

T0 = 1_700_000_000 * 10**9
MS = 10**6
TOPICS = ["joint_states"]
HEAD = 1 + 8 + 8 + 8 + 8 + 4  # opcode, record length, start and end time, uncompressed size, CRC


def write_bag(path: Path, compression: str, n: int = 60, jitter: bool = False) -> Path:
    T = fan_typestore().types
    rng = np.random.default_rng(0)
    with BagWriter(path, compression=compression, chunk_size=600, flush_interval_s=3600.0, fsync=False) as w:
        for i in range(n):
            t = T0 + i * 5 * MS + (int(rng.integers(0, 30)) * MS if jitter else 0)
            w.write("joint_states", T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
                name=[f"j{k}" for k in range(14)], position=rng.normal(size=14), velocity=np.zeros(0),
                effort=np.zeros(0)), t)
    return path


def chunks_of(path: Path):
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def damaged(bag: Path, edit) -> tuple[Path, int]:
    """A copy of `bag` with `edit(data, chunk_offset)` applied to its second chunk."""
    offset = chunks_of(bag)[1].chunk_start_offset
    data = bytearray(bag.read_bytes())
    edit(data, offset)
    out = bag.with_name("damaged_" + bag.name)
    out.write_bytes(bytes(data))
    return out, offset


def records_at(data: bytearray, offset: int) -> int:
    (name_length,) = struct.unpack_from("<I", data, offset + HEAD)
    return offset + HEAD + 4 + name_length + 8


def read_all(path: Path):
    return list(iter_chunks(chunk_plan(path, TOPICS, ordered=False)))


def expect_damaged(path: Path, detail: str):
    return pytest.raises(BagError, match=re.escape(f"{path}: damaged MCAP file ({detail}); try: fan_ros bag recover "
                                                   f"{path} -o RECOVERED.mcap"))


def test_a_wrong_opcode_where_the_index_points(tmp_path):
    bag, offset = damaged(write_bag(tmp_path / "b.mcap", "zstd"), lambda d, o: d.__setitem__(o, 0x07))
    with expect_damaged(bag, f"chunk at byte {offset}: opcode 0x7 where the chunk index points to a chunk"):
        read_all(bag)


def test_a_compression_name_longer_than_any_is_refused_before_it_is_read(tmp_path):
    # (one parser of the chunk head, budget.chunk_head, for the chunk reader and for the index check)
    bag, offset = damaged(write_bag(tmp_path / "b.mcap", "zstd"),
                          lambda d, o: struct.pack_into("<I", d, o + HEAD, 1 << 20))
    with expect_damaged(bag, f"chunk at byte {offset}: a compression name of {1 << 20} bytes"):
        read_all(bag)


def test_records_longer_than_the_chunk_record(tmp_path):
    bag, offset = damaged(write_bag(tmp_path / "b.mcap", "none"),
                          lambda d, o: struct.pack_into("<Q", d, records_at(d, o) - 8, 1 << 30))
    with expect_damaged(bag, f"chunk at byte {offset}: records of {1 << 30} bytes run past the chunk"):
        read_all(bag)


def test_an_unknown_compression_is_named(tmp_path):
    bag, _ = damaged(write_bag(tmp_path / "b.mcap", "zstd"), lambda d, o: d.__setitem__(o + HEAD + 4 + 3, ord("x")))
    with pytest.raises(BagError, match=re.escape(f"{bag}: chunk compression 'zstx' is not supported (zstd, lz4 or none)")):
        read_all(bag)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_payload_that_does_not_decompress(tmp_path, compression):
    def scramble(data, offset):
        start = records_at(data, offset)
        data[start: start + 16] = bytes(16)  # the frame header: no longer a frame

    bag, offset = damaged(write_bag(tmp_path / "b.mcap", compression), scramble)
    with pytest.raises(BagError, match=re.escape(f"{bag}: damaged MCAP file (cannot decompress a {compression} chunk: ")):
        read_all(bag)


def test_a_message_record_shorter_than_its_header(tmp_path):
    def split_first_message(data, offset):
        """Cut the chunk's first message record into a 10-byte message and a record of an unknown opcode
        holding the rest, so the records still chain up to the chunk's end; no CRC, as some writers leave it."""
        p = records_at(data, offset)
        while data[p] != 0x05:
            p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
        length = struct.unpack_from("<Q", data, p + 1)[0]
        struct.pack_into("<Q", data, p + 1, 10)
        data[p + 19] = 0x7F
        struct.pack_into("<Q", data, p + 20, length - 10 - 9)
        struct.pack_into("<I", data, offset + HEAD - 4, 0)

    bag, offset = damaged(write_bag(tmp_path / "b.mcap", "none"), split_first_message)
    with expect_damaged(bag, f"chunk at byte {offset}: a message record shorter than its header"):
        read_all(bag)


def test_log_time_reading_hands_on_the_next_chunks_key(tmp_path):
    bag = write_bag(tmp_path / "jitter.mcap", "lz4", n=120, jitter=True)
    plan = chunk_plan(bag, TOPICS, ordered=True)
    assert len(plan.chunks) > 4
    got = [(c.chunk_offset, c.release_key) for c in iter_chunks(plan)]
    keys = [(c.message_start_time, c.chunk_start_offset) for c in plan.chunks]
    assert got == [(c.chunk_start_offset, key) for c, key in zip(plan.chunks, keys[1:] + [None])]
    assert all(c.release_key is None for c in iter_chunks(chunk_plan(bag, TOPICS, ordered=False)))


def test_a_file_gone_after_planning_is_a_bag_error(tmp_path):
    bag = write_bag(tmp_path / "gone.mcap", "zstd")
    plan = chunk_plan(bag, TOPICS, ordered=False)
    bag.unlink()
    with pytest.raises(BagError, match=re.escape(f"{bag}: cannot read ([Errno 2] No such file or directory")):
        list(iter_chunks(plan))


def _records(sizes, seed=1) -> bytes:
    rng = np.random.default_rng(seed)
    return b"".join(bytes([5]) + struct.pack("<Q", int(n)) + rng.integers(0, 256, int(n)).astype(np.uint8).tobytes()
                    for n in sizes)


def walk(raw: bytes):
    from fan_ros.bagio.chunks import walk_records

    return walk_records(np.frombuffer(raw, np.uint8), raw)


def test_the_record_walk_names_where_a_damaged_chunk_breaks():
    from fan_ros.bagio.errors import DamagedChunkError

    # the few records walked one by one (fewer than a pattern needs), then 5 bytes: not even a record header
    raw = _records([30, 31, 32]) + b"\x05\x01\x02\x03\x04"
    with pytest.raises(DamagedChunkError, match=re.escape(f"record header at byte {3 * 9 + 93} of {len(raw)} runs past "
                                                          "the chunk")):
        walk(raw)
    # a record walked one by one whose length runs past the end (by 10 bytes: less than a record header)
    raw = _records([30, 31]) + bytes([5]) + struct.pack("<Q", 30) + bytes(20)
    with pytest.raises(DamagedChunkError, match=re.escape(f"record at byte {2 * 9 + 61} (length 30) runs past the chunk "
                                                          f"of {len(raw)} bytes")):
        walk(raw)
    # a long regular run (extrapolated, not walked) whose last record is cut: found by the chained-lengths check
    raw = _records([40] * 100)[:-7]
    with pytest.raises(DamagedChunkError, match=re.escape(f"record at byte {99 * 49} runs past the chunk of {len(raw)} "
                                                          "bytes")):
        walk(raw)


@pytest.mark.parametrize("sizes", [[0] * 40, [5, 0], [0], [7, 8] * 40 + [3], [40] * 16, [40] * 17, [12] * 32 + [5] * 33, [1, 2, 3] * 3])
def test_the_record_walk_finds_every_record_of_regular_and_edge_layouts(sizes):
    raw = _records(sizes)
    offsets, lengths = walk(raw)
    assert lengths.tolist() == sizes
    assert offsets.tolist() == np.concatenate([[0], np.cumsum(np.array(sizes) + 9)[:-1]]).tolist()
    assert offsets.dtype == np.int64 and lengths.dtype == np.int64
