"""Writing MCAP bags that survive a crash with at most about a second lost.

The mcap library buffers a chunk in memory until it reaches `chunk_size`; a kill -9 loses that open chunk.
A chunk of joint states and actions alone holds half a minute, so `BagWriter` also closes the chunk and
flushes the file when `flush_interval_s` has passed since the last flush. `fan_ros bag recover` restores
every complete chunk of a file that never got its footer.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Mapping

from mcap.writer import CompressionType, Writer

from .errors import BagError
from .typestore import fan_typestore, schema_text

__all__ = ["BagWriter", "METADATA_NAME"]

#: Name of the MCAP metadata record in which fan_ros notes what a bag is (kind, session, fingerprint).
METADATA_NAME = "fan_ros"


class BagWriter:
    """An MCAP file of ROS 2 (CDR) messages. Use as a context manager; `close()` writes the footer."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Any] | None = None,
        flush_interval_s: float = 1.0,
        chunk_size: int = 1024 * 1024,
        compression: str = "zstd",
        fsync: bool = True,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: exists already; refusing to overwrite a recording")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # never through a link planted at the path; a new file only (unless asked to overwrite)
            flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | (os.O_TRUNC if overwrite else os.O_EXCL)
            self._file = os.fdopen(os.open(self.path, flags, 0o644), "wb")
        except OSError as exc:  # a file where a folder should be, a folder in the way, no permission
            raise BagError(f"{self.path}: cannot create ({exc})") from exc
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in kinds:
            raise BagError(f"{self.path}: unknown compression {compression!r}; use one of {sorted(kinds)}")
        # the data section's CRC too, so a reader can check the whole file (mcap writes 0 without it)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression], enable_data_crcs=True)
        self._writer.start(profile="ros2", library="fan_ros")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self.flush_interval_s = float(flush_interval_s)
        self.fsync = fsync
        self._last_flush = time.monotonic()
        self.message_count = 0
        self.closed = False
        if metadata:
            self.add_metadata(METADATA_NAME, metadata)
            self.flush()

    # -- writing ------------------------------------------------------------------------------------------
    def _channel(self, topic: str, typename: str) -> int:
        key = (topic, typename)
        if key not in self._channels:
            if typename not in self._schemas:
                self._schemas[typename] = self._writer.register_schema(
                    name=typename, encoding="ros2msg", data=schema_text(typename).encode()
                )
            self._channels[key] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[typename]
            )
        return self._channels[key]

    def write_cdr(self, topic: str, typename: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Write an already serialized (CDR) message, as rclpy hands it to a subscriber with raw=True."""
        if self.closed:
            raise BagError(f"{self.path}: writer is closed")
        channel = self._channel(topic, typename)
        sequence = self._sequence.get(channel, 0)
        self._sequence[channel] = sequence + 1
        self._writer.add_message(
            channel_id=channel, log_time=int(log_time_ns), data=bytes(data),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns), sequence=sequence,
        )
        self.message_count += 1
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def write(self, topic: str, msg: object, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Serialize a rosbags message object (from `fan_typestore().types[...]`) and write it."""
        typename = msg.__msgtype__  # type: ignore[attr-defined]
        self.write_cdr(topic, typename, fan_typestore().serialize_cdr(msg, typename), log_time_ns, publish_time_ns)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        # MCAP metadata values are strings; nested values are stored as JSON.
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the open chunk and push it to the OS (and to disk with fsync), so a crash cannot lose it."""
        self._writer.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self.closed:
            return
        self._writer.finish()
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True

    def abandon(self) -> None:
        """Stop without a footer (after a write failed: a full disk would fail the footer too): the chunks
        flushed so far stay on disk for `fan_ros bag recover`."""
        if self.closed:
            return
        self.closed = True
        try:
            self._file.close()
        except OSError:  # the buffered tail could not be written either
            pass

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
