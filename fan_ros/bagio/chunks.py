"""Reading the messages of chosen topics of a bare .mcap file one whole chunk at a time, with numpy.

The mcap library makes a Python object per message (the Message record, a tuple for the channel and schema),
which costs about 10 us a message. Here a chunk is read with one `read`, decompressed with the libraries the
mcap library itself uses (zstandard, lz4.frame), its CRC checked as `validate_crcs=True` does, and its
records found without a Python object each: a few record headers are walked in Python, the pattern of record
lengths they show (two topics written alternately give a period of two) is extrapolated over the rest of the
chunk, and every extrapolated record start is checked against the length its header holds. A start is only
ever accepted when the record before it, itself accepted, ends exactly there: what comes out is the record
walk itself, found at numpy speed; where the pattern breaks, the walk goes on in Python from the last
accepted record and looks for a new pattern.

What `iter_chunks` yields is, per chunk, arrays over the messages of the wanted channels in record order:
channel id, log time, record position, and where each payload lies in the decompressed chunk. Chunks come in
the order the mcap library opens them: the summary's order for file-order reading, and (start time, file
offset) order for log-time reading, with the key of the next chunk so that a caller can emit, in log-time
order, exactly the messages the mcap library would have emitted before opening it (`release_key`).

Only files the mcap library would read through its chunk index take this path (`chunk_plan` says None for
any other: no summary, no chunk index, channels that are not CDR or have no schema); the callers then use the
per-message path, so results never depend on which path ran.
"""

from __future__ import annotations

import queue
import struct
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, ChunkIndex, Schema

from .budget import check_chunk_bounds, chunk_head, damaged, decompress_chunk
from .errors import BagError, DamagedChunkError
from .reader import check_complete

__all__ = ["ChunkPlan", "ChunkMessages", "chunk_plan", "iter_chunks", "walk_records"]

OP_MESSAGE = 0x05
#: Record headers walked in Python before a pattern of lengths is extrapolated.
PROBE_RECORDS = 16
#: Longest period of record lengths looked for (topics written in turn, each with a fixed message size).
MAX_PERIOD = 8
#: Chunks read and decompressed ahead of the one being decoded.
PREFETCH_CHUNKS = 4
_MESSAGE_HEAD = 22  # channel id u16, sequence u32, log time u64, publish time u64


@dataclass(frozen=True)
class ChunkPlan:
    """What a chunk-speed read of some topics of a bag needs from its summary."""

    path: Path
    channels: dict[int, Channel]  # the wanted channels
    schemas: dict[int, Schema]
    chunks: list[ChunkIndex]  # in the order the mcap library opens them
    ordered: bool
    wanted: np.ndarray  # bool per channel id (u16): whether its messages are wanted


@dataclass
class ChunkMessages:
    """The messages of the wanted channels in one chunk, in record order."""

    chunk_offset: int
    buffer: np.ndarray  # uint8, the decompressed records of the chunk
    channel: np.ndarray  # uint16
    log_time: np.ndarray  # int64
    position: np.ndarray  # int64, the record's offset in the chunk (orders messages within it)
    data_start: np.ndarray  # int64, payload offsets into `buffer`
    data_length: np.ndarray  # int64
    #: For log-time reading: (start time, file offset) of the chunk the mcap library opens next (None after
    #: the last); every message whose (log time, chunk offset) is below it is emitted before that chunk opens.
    release_key: tuple[int, int] | None = None


def chunk_plan(path: str | Path, topics: Sequence[str], *, ordered: bool) -> ChunkPlan | None:
    """The chunks to read for `topics`, or None when the mcap library would not read this file by its chunk
    index or a wanted channel is not plain CDR with a schema (the per-message path then reads it)."""
    path = Path(path)
    if not path.is_file():
        return None
    check_complete(path)
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, KeyError, struct.error) as exc:
        raise damaged(path, f"summary: {exc}") from exc
    if summary is None or not summary.chunk_indexes:
        return None
    wanted = set(topics)
    channels = {cid: ch for cid, ch in summary.channels.items() if ch.topic in wanted}
    for channel in channels.values():
        if channel.message_encoding != "cdr" or channel.schema_id not in summary.schemas:
            return None
    chunks = []
    file_size = path.stat().st_size
    for index in summary.chunk_indexes:
        # within the file and the budget before anything is read; then the mcap library's choice for these topics
        check_chunk_bounds(path, index.chunk_start_offset, index.chunk_length, index.uncompressed_size, file_size)
        if not index.message_index_offsets or any(cid in channels for cid in index.message_index_offsets):
            chunks.append(index)
    if ordered:
        chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    wanted = np.zeros(1 << 16, dtype=bool)
    wanted[list(channels)] = True
    return ChunkPlan(path, channels, dict(summary.schemas), chunks, ordered, wanted)


def _at_every_byte(raw: bytes, dtype: str) -> np.ndarray:
    """A view of `raw` whose element i is the little-endian number starting at byte i: gathering numbers at
    record offsets is then one fancy index (unaligned loads), not a byte gather and a reshape."""
    width = np.dtype(dtype).itemsize
    return np.ndarray(shape=(max(len(raw) - width + 1, 0),), dtype=dtype, buffer=raw, offset=0, strides=(1,))


def walk_records(buf: np.ndarray, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, lengths) of every record of a decompressed chunk, exactly as a sequential walk finds them.

    Raises DamagedChunkError (a ValueError) when a record runs past the end (a damaged chunk).
    """
    size = len(raw)
    u64 = _at_every_byte(raw, "<u8")
    parts_off: list[np.ndarray] = []
    parts_len: list[np.ndarray] = []
    pos = 0
    unpack = struct.Struct("<Q").unpack_from
    while pos < size:
        starts, lengths = [], []
        p = pos
        while p < size and len(starts) < PROBE_RECORDS:
            if p + 9 > size:
                raise DamagedChunkError(f"record header at byte {p} of {size} runs past the chunk")
            (length,) = unpack(raw, p + 1)
            if p + 9 + length > size:
                raise DamagedChunkError(f"record at byte {p} (length {length}) runs past the chunk of {size} bytes")
            starts.append(p)
            lengths.append(length)
            p += 9 + length
        parts_off.append(np.array(starts, dtype=np.int64))
        parts_len.append(np.array(lengths, dtype=np.int64))
        pos = p
        if pos >= size:
            break
        steps = np.array(lengths, dtype=np.int64) + 9
        period = next((k for k in range(1, min(MAX_PERIOD, len(steps) // 2) + 1)
                       if np.array_equal(steps[k:], steps[:-k])), None)
        if period is None:
            continue  # no pattern: walk on in Python
        pattern = steps[-period:]
        reps = (size - pos) // int(pattern.sum()) + 2
        predicted = pos + np.concatenate([[0], np.cumsum(np.tile(pattern, reps))[:-1]])
        predicted = predicted[predicted + 9 <= size]
        if not predicted.size:
            continue
        found = np.minimum(u64[predicted + 1], np.uint64(size)).astype(np.int64)
        ends = predicted + 9 + found
        chained = ends[:-1] == predicted[1:]
        bad = np.flatnonzero(~chained)
        last = int(bad[0]) if bad.size else len(predicted) - 1  # predicted[: last + 1] are true record starts
        if ends[last] > size:
            raise DamagedChunkError(f"record at byte {int(predicted[last])} runs past the chunk of {size} bytes")
        parts_off.append(predicted[: last + 1])
        parts_len.append(found[: last + 1])
        pos = int(ends[last])
    return np.concatenate(parts_off), np.concatenate(parts_len)


def _load(f, path: Path, index: ChunkIndex) -> bytes:
    """A chunk's decompressed records, CRC checked (file reading, decompression and the CRC release the GIL)."""
    f.seek(index.chunk_start_offset)
    record = f.read(index.chunk_length)
    at = f"chunk at byte {index.chunk_start_offset}"
    head = chunk_head(path, record, index.chunk_start_offset, len(record))
    records = memoryview(record)[head.data_start : head.data_start + head.data_length]
    raw = decompress_chunk(path, head.compression, records, head.size, at)
    if head.crc != 0:
        found = zlib.crc32(raw)
        if found != head.crc:
            raise damaged(path, f"{at}: CRC of its records {found:#010x}, expected {head.crc:#010x}")
    return raw


def _parse(plan: ChunkPlan, index: ChunkIndex, raw: bytes) -> ChunkMessages:
    """The wanted channels' messages of a chunk's decompressed records."""
    buf = np.frombuffer(raw, dtype=np.uint8)
    try:
        offsets, lengths = walk_records(buf, raw)
    except ValueError as exc:
        raise damaged(plan.path, f"chunk at byte {index.chunk_start_offset}: {exc}") from exc
    messages = buf[offsets] == OP_MESSAGE
    if not messages.all():
        offsets, lengths = offsets[messages], lengths[messages]
    if np.any(lengths < _MESSAGE_HEAD):
        raise damaged(plan.path, f"chunk at byte {index.chunk_start_offset}: a message record shorter than its header")
    channel = _at_every_byte(raw, "<u2")[offsets + 9].astype(np.int64)
    keep = plan.wanted[channel]
    if not keep.all():
        offsets, lengths, channel = offsets[keep], lengths[keep], channel[keep]
    log_time = _at_every_byte(raw, "<u8")[offsets + 15].astype(np.int64)
    return ChunkMessages(index.chunk_start_offset, buf, channel, log_time, offsets,
                         offsets + 9 + _MESSAGE_HEAD, lengths - _MESSAGE_HEAD)


def _loader(plan: ChunkPlan, out: "queue.Queue", stop: threading.Event) -> None:
    try:
        with open(plan.path, "rb") as f:
            for index in plan.chunks:
                if stop.is_set():
                    return
                out.put((index, _load(f, plan.path, index)))
    except BaseException as exc:  # handed to the reader, raised where the chunk would have been
        out.put((None, exc))
        return
    out.put((None, None))


def iter_chunks(plan: ChunkPlan) -> Iterator[ChunkMessages]:
    """Every planned chunk's messages of the wanted channels, CRC checked; BagError names a damaged file.

    A thread reads, decompresses and CRC-checks the next chunks (at most PREFETCH_CHUNKS ahead) while the
    caller decodes this one: those steps release the GIL, so on two cores they cost almost nothing more.
    """
    out: queue.Queue = queue.Queue(maxsize=PREFETCH_CHUNKS)
    stop = threading.Event()
    thread = threading.Thread(target=_loader, args=(plan, out, stop), name="fan_ros-chunk-loader", daemon=True)
    thread.start()
    try:
        for i in range(len(plan.chunks) + 1):
            index, raw = out.get()
            if index is None:
                if raw is None:
                    return
                if isinstance(raw, OSError) and not isinstance(raw, BagError):
                    raise BagError(f"{plan.path}: cannot read ({raw})") from raw
                raise raw
            chunk = _parse(plan, index, raw)
            if plan.ordered and i + 1 < len(plan.chunks):
                following = plan.chunks[i + 1]
                chunk.release_key = (following.message_start_time, following.chunk_start_offset)
            yield chunk
    finally:
        stop.set()
        while thread.is_alive():  # let a loader blocked on a full queue see the stop
            try:
                out.get_nowait()
            except queue.Empty:
                thread.join(0.01)
