"""What reading one MCAP chunk may cost: a bag is untrusted input, and a chunk's sizes are its own claims.

A 124 kB bag whose zstd chunk (no content size) inflated to 1 GiB took 4.1 GB to compute statistics over; an
lz4 chunk claiming 4096 bytes inflated to 512 MiB (sizes never compared); a chunk index claiming 2^40 bytes
ended in a MemoryError at `f.read`. So every chunk is held to:
- a declared decompressed size of at most MAX_CHUNK_BYTES (the mcap library's own answer to this is
  `record_size_limit`, which bounds the compressed record only);
- a compressed frame whose own content size, where it states one, is the chunk's declared size;
- decompressed bytes equal to the declared size, never more (decompression stops there);
- a record that lies inside the file.
`decompress_chunk` is how fan_ros's own chunk reader (bagio.chunks) and `bag recover` decompress;
`check_chunk_indexes` vets a file's chunks before the mcap library reads them (bagio.reader); `chunk_head` is
the one parser of a chunk record's head for both."""

from __future__ import annotations

import os
import struct
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from .errors import BagError

__all__ = ["MAX_CHUNK_BYTES", "OP_CHUNK", "ChunkHead", "chunk_head", "damaged", "decompress_chunk", "check_chunk_indexes",
           "check_chunk_bounds"]

#: The largest decompressed chunk read (bytes). fan_ros writes 1 MiB chunks; a chunk holds more only when one
#: message is larger (a camera frame: 2.7 MB at 1280x720), so 256 MiB is far beyond any real bag.
MAX_CHUNK_BYTES = 256 * 2**20

OP_CHUNK = 0x06
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start time, end time, uncompressed size, crc
_FRAME_HEAD_BYTES = 32  # enough for a zstd or lz4 frame header (at most 18 and 19 bytes)
#: The longest compression name a chunk may give ("zstd", "lz4" or ""; anything longer is damage).
MAX_COMPRESSION_NAME = 64
#: Bytes that always hold a chunk's head (up to its records' length) and the head of its compressed frame.
HEAD_AND_FRAME_BYTES = _CHUNK_HEAD.size + 4 + MAX_COMPRESSION_NAME + 8 + _FRAME_HEAD_BYTES
_local = threading.local()


def damaged(path: Path, detail: str) -> BagError:
    return BagError(f"{path}: damaged MCAP file ({detail}); try: fan_ros bag recover {path} -o RECOVERED.mcap")


@dataclass(frozen=True)
class ChunkHead:
    """What a chunk record says of itself before its records: sizes, CRC, compression, where the records lie."""

    size: int  # decompressed bytes declared
    crc: int  # of the decompressed records; 0 = not written
    compression: str
    data_start: int  # offset of the (compressed) records in the record
    data_length: int


def chunk_head(path: Path, buf: bytes | memoryview, offset: int, record_length: int) -> ChunkHead:
    """The head of the chunk record at file `offset` whose first bytes are `buf` (the whole record, or at least
    HEAD_AND_FRAME_BYTES of it) and whose index says it is `record_length` bytes long; BagError naming the file
    where the head is cut short, is not a chunk's, or places its records outside the record."""
    at = f"chunk at byte {offset}"
    if len(buf) < _CHUNK_HEAD.size + 4:
        raise damaged(path, f"{at} is cut short")
    opcode, _, _, _, size, crc = _CHUNK_HEAD.unpack_from(buf, 0)
    if opcode != OP_CHUNK:
        raise damaged(path, f"{at}: opcode {opcode:#x} where the chunk index points to a chunk")
    (name_length,) = struct.unpack_from("<I", buf, _CHUNK_HEAD.size)
    if name_length > MAX_COMPRESSION_NAME:
        raise damaged(path, f"{at}: a compression name of {name_length} bytes")
    name_start = _CHUNK_HEAD.size + 4
    data_start = name_start + name_length + 8
    if data_start > len(buf):
        raise damaged(path, f"{at} is cut short")
    compression = bytes(buf[name_start : name_start + name_length]).decode(errors="replace")
    (data_length,) = struct.unpack_from("<Q", buf, data_start - 8)
    if data_start + data_length > record_length:
        raise damaged(path, f"{at}: records of {data_length} bytes run past the chunk")
    return ChunkHead(size, crc, compression, data_start, data_length)


def _frame_content_size(compression: str, head: bytes) -> int | None:
    """The decompressed size a zstd or lz4 frame header states, or None where it states none."""
    try:
        if compression == "zstd":
            import zstandard

            size = zstandard.frame_content_size(bytes(head))
            return None if size < 0 else int(size)
        if compression == "lz4":
            import lz4.frame

            size = lz4.frame.get_frame_info(bytes(head)).get("content_size", 0)
            return int(size) if size else None
    except Exception:  # noqa: BLE001 - not a frame header: decompression says so with the details
        return None
    return None


def check_chunk_bounds(path: Path, offset: int, length: int, size: int, file_size: int) -> None:
    """A chunk record at `offset` of `length` bytes declaring `size` decompressed bytes, in a file of
    `file_size` bytes: refused (BagError naming the file) unless it lies in the file and fits the budget."""
    at = f"chunk at byte {offset}"
    if offset < 0 or length < 0 or offset + length > file_size:
        raise damaged(path, f"{at}: its index says {length} bytes, past the end of the {file_size}-byte file")
    if size > MAX_CHUNK_BYTES:
        raise damaged(path, f"{at} declares {size} decompressed bytes, over the {MAX_CHUNK_BYTES} this reader takes")


def decompress_chunk(path: Path, compression: str, data: Any, size: int, at: str = "a chunk") -> bytes:
    """The `size` bytes a chunk's `data` decompresses to, never more: a frame that states another size, or
    that holds more or fewer bytes than declared, is a damaged chunk (BagError naming the file)."""
    if size > MAX_CHUNK_BYTES:
        raise damaged(path, f"{at} declares {size} decompressed bytes, over the {MAX_CHUNK_BYTES} this reader takes")
    stated = _frame_content_size(compression, memoryview(data)[:_FRAME_HEAD_BYTES])
    if stated is not None and stated != size:
        raise damaged(path, f"{at}: its {compression} frame states {stated} bytes, the chunk {size}")
    try:
        if compression == "zstd":
            # one decompressor per thread (they are not thread-safe); unlike zstandard.decompress(), which makes
            # one per call, a kept one lets the loader thread decompress while the caller decodes. Without a
            # content size in the frame, max_output_size is where it stops.
            if not hasattr(_local, "zstd"):
                import zstandard

                _local.zstd = zstandard.ZstdDecompressor()
            raw = _local.zstd.decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            decompressor = lz4.frame.LZ4FrameDecompressor()
            raw = decompressor.decompress(bytes(data), max_length=size)
            if not decompressor.eof:
                raise damaged(path, f"{at}: its lz4 frame holds more than the {size} bytes declared")
        elif compression == "":
            raw = bytes(data)
        else:
            raise BagError(f"{path}: chunk compression {compression!r} is not supported (zstd, lz4 or none)")
    except BagError:
        raise
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError: a corrupted chunk
        raise damaged(path, f"cannot decompress a {compression} chunk: {exc}") from exc
    if len(raw) != size:
        raise damaged(path, f"{at} decompressed to {len(raw)} bytes, declared {size}")
    return raw


def check_chunk_indexes(path: Path, f: IO[bytes], summary: Any) -> None:
    """Vet every chunk a summary indexes before the mcap library reads it (it decompresses a chunk to whatever
    size its record declares, and an lz4 chunk to whatever it holds): bounds and budget from the index, then
    each chunk record's own head and its frame's stated content size. A few dozen bytes read per chunk."""
    if summary is None:
        return
    file_size = os.fstat(f.fileno()).st_size
    for index in summary.chunk_indexes:
        offset = index.chunk_start_offset
        check_chunk_bounds(path, offset, index.chunk_length, index.uncompressed_size, file_size)
        f.seek(offset)
        buf = f.read(min(index.chunk_length, HEAD_AND_FRAME_BYTES))
        head = chunk_head(path, buf, offset, index.chunk_length)
        at = f"chunk at byte {offset}"
        if head.size != index.uncompressed_size:
            raise damaged(path, f"{at} declares {head.size} decompressed bytes, its index {index.uncompressed_size}")
        if head.compression == "" and head.data_length != head.size:
            raise damaged(path, f"{at} declares {head.size} decompressed bytes, holds {head.data_length}")
        frame = buf[head.data_start : head.data_start + _FRAME_HEAD_BYTES]
        stated = _frame_content_size(head.compression, frame)
        if stated is not None and stated != head.size:
            raise damaged(path, f"{at}: its {head.compression} frame states {stated} bytes, the chunk {head.size}")
        if head.compression == "lz4" and stated is None:
            # (the mcap library would inflate it without bound; `bag recover` reads it within the budget)
            raise damaged(path, f"{at}: an lz4 frame that states no content size")
