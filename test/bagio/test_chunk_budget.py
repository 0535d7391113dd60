"""Decompression bombs and lying sizes (issue 27): a chunk is read within a budget in every path that reads one
(fan_ros's chunk reader behind `stats compute`, the mcap library behind read_messages, `bag recover`): refused
with the file named, and without allocating what the chunk claims or holds."""

from __future__ import annotations

import tracemalloc
import zlib
from pathlib import Path

import pytest
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Schema, Statistics

from fan_ros.bagio.budget import MAX_CHUNK_BYTES
from fan_ros.bagio.chunks import chunk_plan, iter_chunks
from fan_ros.bagio.errors import BagError
from fan_ros.bagio.reader import read_messages, recover

MAGIC = b"\x89MCAP0\r\n"
TOPIC = "/chatter"
MiB = 2**20


def messages_bytes(n: int) -> bytes:
    """The records of n std_msgs/String messages on channel 1, as a chunk holds them."""
    builder = RecordBuilder()
    for i in range(n):
        Message(channel_id=1, sequence=i, log_time=1000 + i, publish_time=1000 + i,
                data=b"\x00\x01\x00\x00" + b"\x06\x00\x00\x00hello\x00").write(builder)
    return builder.end()


def write_mcap(path: Path, compression: str, data: bytes, declared: int, crc: int = 0,
               index_length: int | None = None) -> Path:
    """An MCAP file of one chunk whose compressed `data` and declared size are whatever the test says, with a
    complete summary (schema, channel, chunk index, statistics) pointing at it."""
    schema = Schema(id=1, name="std_msgs/msg/String", encoding="ros2msg", data=b"string data")
    channel = Channel(id=1, topic=TOPIC, message_encoding="cdr", schema_id=1, metadata={})
    b = RecordBuilder()
    b.write(MAGIC)
    Header(profile="ros2", library="test").write(b)
    schema.write(b)
    channel.write(b)
    start = b.count
    Chunk(compression=compression, data=data, message_start_time=1000, message_end_time=1000,
          uncompressed_crc=crc, uncompressed_size=declared).write(b)
    length = b.count - start
    DataEnd(data_section_crc=0).write(b)
    summary_start = b.count
    schema.write(b)
    channel.write(b)
    ChunkIndex(chunk_length=length if index_length is None else index_length, chunk_start_offset=start,
               compression=compression, compressed_size=len(data), message_end_time=1000, message_index_length=0,
               message_index_offsets={}, message_start_time=1000, uncompressed_size=declared).write(b)
    Statistics(attachment_count=0, channel_count=1, channel_message_counts={1: 1}, chunk_count=1, message_count=1,
               message_end_time=1000, message_start_time=1000, metadata_count=0, schema_count=1).write(b)
    Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(b)
    b.write(MAGIC)
    path.write_bytes(b.end())
    return path


def zstd_without_content_size(size: int) -> bytes:
    import zstandard

    compressor = zstandard.ZstdCompressor(write_content_size=False)
    chunk = compressor.compressobj()
    zero = bytes(MiB)
    out = b"".join(chunk.compress(zero) for _ in range(size // MiB))
    return out + chunk.flush()


def every_path(path: Path) -> dict[str, BaseException | int]:
    """What each reader does with `path`: the number of messages it read, or the error it raised."""
    outcomes: dict[str, BaseException | int] = {}
    for name, read in (
        ("chunk reader", lambda: sum(len(c.log_time) for c in iter_chunks(chunk_plan(path, [TOPIC], ordered=True)))),
        ("mcap library", lambda: sum(1 for _ in read_messages(path))),
    ):
        try:
            outcomes[name] = read()
        except BagError as exc:
            outcomes[name] = exc
    out = path.with_name(path.stem + "_recovered.mcap")
    report = recover(path, out)
    outcomes["recover"] = report.messages if report.stopped_by in ("end of file", "EndOfFile") else BagError(report.stopped_by)
    out.unlink()
    return outcomes


def test_an_honest_hand_made_bag_reads_the_same_in_every_path(tmp_path):
    """(So the bags below differ from a valid one only in what each test changes.)"""
    import zstandard

    records = messages_bytes(20)
    for compression, data in (("", records), ("zstd", zstandard.ZstdCompressor().compress(records))):
        path = write_mcap(tmp_path / f"honest_{compression or 'none'}.mcap", compression, data, len(records),
                          crc=zlib.crc32(records))
        assert every_path(path) == {"chunk reader": 20, "mcap library": 20, "recover": 20}


@pytest.mark.parametrize("name, build, cause", [
    ("zstd, no content size, 1 GiB declared and held",
     lambda: ("zstd", zstd_without_content_size(1024 * MiB), 1024 * MiB), "over the 268435456 this reader takes"),
    ("zstd, no content size, 64 MiB held, 4 kB declared",
     lambda: ("zstd", zstd_without_content_size(64 * MiB), 4096), "cannot decompress a zstd chunk|decompressed to|decompression error"),
    ("zstd, its frame states 64 MiB, 4 kB declared",
     lambda: ("zstd", __import__("zstandard").ZstdCompressor().compress(bytes(64 * MiB)), 4096),
     "its zstd frame states 67108864 bytes, the chunk 4096"),
    ("lz4, no content size, 64 MiB held, 4 kB declared",
     lambda: ("lz4", __import__("lz4.frame").frame.compress(bytes(64 * MiB), store_size=False), 4096),
     "lz4 frame (holds more than|that states no content size)"),
    ("lz4, its frame states 64 MiB, 4 kB declared",
     lambda: ("lz4", __import__("lz4.frame").frame.compress(bytes(64 * MiB)), 4096), "its lz4 frame states 67108864"),
    ("uncompressed, fewer bytes than declared",
     lambda: ("", messages_bytes(3), 4096), r"decompressed to \d+ bytes, declared 4096|declares 4096 decompressed bytes, holds \d+"),
])
def test_a_chunk_that_lies_or_inflates_is_refused_everywhere_without_inflating(tmp_path, name, build, cause):
    import re

    compression, data, declared = build()
    path = write_mcap(tmp_path / "bomb.mcap", compression, data, declared)
    tracemalloc.start()
    try:
        outcomes = every_path(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    for reader, outcome in outcomes.items():
        assert isinstance(outcome, BagError), f"{name}: {reader} read {outcome} messages"
        assert re.search(cause, str(outcome)), f"{name}: {reader}: {outcome}"
        if reader != "recover":  # (recover's report carries the cause, the file is its source)
            assert str(path) in str(outcome), f"{reader}: {outcome}"
    assert peak < 24 * MiB, f"{name}: {peak / MiB:.0f} MiB allocated"  # never what the chunk claims or holds


def test_a_chunk_index_claiming_a_terabyte_is_refused_before_any_read(tmp_path):
    records = messages_bytes(3)
    path = write_mcap(tmp_path / "terabyte.mcap", "", records, len(records), index_length=2**40)
    with pytest.raises(BagError, match=r"terabyte.mcap: damaged MCAP file \(chunk at byte \d+: its index says "
                                       r"1099511627776 bytes, past the end"):
        chunk_plan(path, [TOPIC], ordered=True)
    with pytest.raises(BagError, match="past the end"):
        list(read_messages(path))


def test_the_budget_is_far_beyond_any_chunk_fan_ros_writes():
    from fan_ros.bagio.writer import BagWriter
    import inspect

    chunk_size = inspect.signature(BagWriter).parameters["chunk_size"].default
    assert MAX_CHUNK_BYTES >= 64 * chunk_size and MAX_CHUNK_BYTES >= 64 * 1280 * 720 * 3  # a D435 frame
