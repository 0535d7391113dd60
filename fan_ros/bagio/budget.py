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
`check_chunk_indexes` vets a file's chunks before the mcap library reads them (bagio.reader)."""

from __future__ import annotations

import os
import struct
import threading
from pathlib import Path
from typing import IO, Any

from .errors import BagError

__all__ = ["MAX_CHUNK_BYTES", "decompress_chunk", "check_chunk_indexes", "check_chunk_bounds"]

#: The largest decompressed chunk read (bytes). fan_ros writes 1 MiB chunks; a chunk holds more only when one
#: message is larger (a camera frame: 2.7 MB at 1280x720), so 256 MiB is far beyond any real bag.
MAX_CHUNK_BYTES = 256 * 2**20

OP_CHUNK = 0x06
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start time, end time, uncompressed size, crc
_FRAME_HEAD_BYTES = 32  # enough for a zstd or lz4 frame header (at most 18 and 19 bytes)
_local = threading.local()


def _damaged(path: Path, detail: str) -> BagError:
    return BagError(f"{path}: damaged MCAP file ({detail}); try: fan_ros bag recover {path} -o RECOVERED.mcap")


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
        raise _damaged(path, f"{at}: its index says {length} bytes, past the end of the {file_size}-byte file")
    if size > MAX_CHUNK_BYTES:
        raise _damaged(path, f"{at} declares {size} decompressed bytes, over the {MAX_CHUNK_BYTES} this reader takes")


def decompress_chunk(path: Path, compression: str, data: Any, size: int, at: str = "a chunk") -> bytes:
    """The `size` bytes a chunk's `data` decompresses to, never more: a frame that states another size, or
    that holds more or fewer bytes than declared, is a damaged chunk (BagError naming the file)."""
    if size > MAX_CHUNK_BYTES:
        raise _damaged(path, f"{at} declares {size} decompressed bytes, over the {MAX_CHUNK_BYTES} this reader takes")
    stated = _frame_content_size(compression, memoryview(data)[:_FRAME_HEAD_BYTES])
    if stated is not None and stated != size:
        raise _damaged(path, f"{at}: its {compression} frame states {stated} bytes, the chunk {size}")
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
                raise _damaged(path, f"{at}: its lz4 frame holds more than the {size} bytes declared")
        elif compression == "":
            raw = bytes(data)
        else:
            raise BagError(f"{path}: chunk compression {compression!r} is not supported (zstd, lz4 or none)")
    except BagError:
        raise
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError: a corrupted chunk
        raise _damaged(path, f"cannot decompress a {compression} chunk: {exc}") from exc
    if len(raw) != size:
        raise _damaged(path, f"{at} decompressed to {len(raw)} bytes, declared {size}")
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
        head = f.read(_CHUNK_HEAD.size + 4)
        at = f"chunk at byte {offset}"
        if len(head) < _CHUNK_HEAD.size + 4:
            raise _damaged(path, f"{at} is cut short")
        opcode, _, _, _, size, _ = _CHUNK_HEAD.unpack_from(head, 0)
        if opcode != OP_CHUNK:
            raise _damaged(path, f"{at}: opcode {opcode:#x} where the chunk index points to a chunk")
        if size != index.uncompressed_size:
            raise _damaged(path, f"{at} declares {size} decompressed bytes, its index {index.uncompressed_size}")
        (name_length,) = struct.unpack_from("<I", head, _CHUNK_HEAD.size)
        if name_length > 64:
            raise _damaged(path, f"{at}: a compression name of {name_length} bytes")
        rest = f.read(name_length + 8 + _FRAME_HEAD_BYTES)
        compression = rest[:name_length].decode(errors="replace")
        (data_length,) = struct.unpack_from("<Q", rest.ljust(name_length + 8, b"\0"), name_length)
        if data_length > index.chunk_length:
            raise _damaged(path, f"{at}: records of {data_length} bytes run past the chunk")
        if compression == "" and data_length != size:
            raise _damaged(path, f"{at} declares {size} decompressed bytes, holds {data_length}")
        frame = rest[name_length + 8:]
        stated = _frame_content_size(compression, frame)
        if stated is not None and stated != size:
            raise _damaged(path, f"{at}: its {compression} frame states {stated} bytes, the chunk {size}")
        if compression == "lz4" and stated is None:
            # (the mcap library would inflate it without bound; `bag recover` reads it within the budget)
            raise _damaged(path, f"{at}: an lz4 frame that states no content size")
