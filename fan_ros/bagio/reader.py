"""Reading chosen topics of bare .mcap files and rosbag2 directories, and recovering crashed recordings.

Bare .mcap files are read with the mcap library (summary-indexed, so topic filtering skips unrelated
chunks); rosbag2 directories (metadata.yaml, mcap or sqlite3 storage) with rosbags. Messages are decoded
with the rosbags typestore of `typestore.py`, learning unknown types from the schemas a bag embeds.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import stat
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple, Sequence

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from zstandard import ZstdError

from .budget import check_chunk_indexes, decompress_chunk
from .errors import BagError, MessageTypeError, TruncatedBagError
from .typestore import deserialize_cdr, fan_typestore, register_schema
from .writer import METADATA_NAME

__all__ = [
    "RawMessage",
    "TopicInfo",
    "BagInfo",
    "RecoveryReport",
    "bag_files",
    "bag_info",
    "read_messages",
    "decode",
    "recover",
    "check_complete",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"


class RawMessage(NamedTuple):
    """One serialized message as stored: topic, type, log time [ns], CDR bytes, and the file it came from.

    A tuple, not a dataclass: millions are made per bag and tuple construction is the cheapest.
    """

    topic: str
    typename: str
    log_time_ns: int
    data: bytes
    schema: str
    source: str


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    typename: str
    count: int


@dataclass
class BagInfo:
    path: str
    files: list[str]
    topics: dict[str, TopicInfo]
    start_ns: int | None
    end_ns: int | None
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) / 1e9

    @property
    def kind(self) -> str:
        """What the recording says it is (calibration, demonstrations, deployment), or 'unknown'."""
        return str(self.metadata.get(METADATA_NAME, {}).get("kind", "unknown"))


def _is_rosbag2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def bag_files(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Expand arguments into bags: .mcap files and rosbag2 directories; other directories are searched."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BagError(f"{path}: no such file or directory")
        if path.is_file():
            found.append(path)
        elif _is_rosbag2_dir(path):
            found.append(path)
        else:
            rosbag2_dirs = sorted({p.parent for p in path.rglob("metadata.yaml")})
            mcaps = sorted(p for p in path.rglob("*.mcap") if not any(d in p.parents for d in rosbag2_dirs))
            if not rosbag2_dirs and not mcaps:
                raise BagError(f"{path}: no .mcap files or rosbag2 directories inside")
            found.extend(sorted(rosbag2_dirs + mcaps))
    return found


def check_complete(path: str | os.PathLike[str]) -> None:
    """Raise unless `path` is an MCAP file with both magics (a crashed recorder leaves no footer)."""
    path = Path(path)
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):  # a FIFO or a device would block the read below, or never end
            raise BagError(f"{path}: not a regular file (a directory, device or FIFO); refusing to read it")
        size = info.st_size
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            if head != MCAP_MAGIC:
                raise BagError(f"{path}: not an MCAP file (bad magic {head!r})")
            if size < 2 * len(MCAP_MAGIC):
                raise TruncatedBagError(str(path), f"only {size} bytes")
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            if f.read() != MCAP_MAGIC:
                raise TruncatedBagError(str(path), f"{size} bytes, no closing magic")
    except OSError as exc:
        if isinstance(exc, BagError):
            raise
        raise BagError(f"{path}: cannot read ({exc})") from exc


def _mcap_messages(path: Path, topics: Sequence[str] | None, ordered: bool) -> Iterator[RawMessage]:
    check_complete(path)
    source = str(path)
    schema_texts: dict[int, tuple[str, str]] = {}
    checked: set[int] = set()
    with open(path, "rb") as f:
        try:
            # chunk CRCs checked: flipped bits in a chunk (bit rot, a bad copy) are an error, not numbers
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            unindexed = summary is None or (not summary.chunk_indexes and summary.statistics is not None
                                            and summary.statistics.chunk_count > 0)
            if unindexed:  # the library would stream and inflate every chunk to whatever it claims, unvetted
                raise BagError(f"{path}: MCAP file has no chunk index (no summary section), so its chunks cannot be "
                               f"vetted before reading; rewrite it with: fan_ros bag recover {path} -o OUT.mcap")
            check_chunk_indexes(path, f, summary)  # (the library inflates a chunk to what it claims)
            for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=ordered):
                if channel.id not in checked:
                    if channel.message_encoding != "cdr":
                        raise MessageTypeError(f"{path}: topic {channel.topic} is encoded as {channel.message_encoding!r}, not ROS 2 CDR")
                    checked.add(channel.id)
                sid = schema.id if schema else 0
                if sid not in schema_texts:
                    schema_texts[sid] = (schema.name, schema.data.decode()) if schema else ("", "")
                name, text = schema_texts[sid]
                yield RawMessage(channel.topic, name, message.log_time, message.data, text, source)
        except (McapError, CRCValidationError, ZstdError, UnicodeDecodeError) as exc:  # (a corrupted zstd chunk
            # fails to decompress; a schema or topic name that is not UTF-8 fails to decode)
            raise BagError(f"{path}: damaged MCAP file ({exc}); try: fan_ros bag recover {path} -o RECOVERED.mcap") from exc


#: The largest rosbag2 metadata.yaml handed to rosbags (rosbag2 writes a few kilobytes; rosbags reads it whole).
MAX_ROSBAG2_METADATA_BYTES = 1 << 20
_YAML_ALIAS = re.compile(r"(^|[\s\[{,:-])[&*][^\s\[\]{},]+", re.MULTILINE)


def _check_rosbag2_metadata(path: Path) -> None:
    """A rosbag2 folder's metadata.yaml before rosbags parses it: a regular file within the size cap and without
    YAML anchors or aliases (rosbag2 writes none; a few nested aliases expand to gigabytes in any YAML loader).
    The test for aliases is textual and errs on the side of refusing: `&`/`*` starting a plain word."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagError(f"{meta}: " + ("not a regular file; refusing to read it" if meta.exists() else
                                      "no such file; a rosbag2 folder describes its recording there"))
    size = meta.stat().st_size
    if size > MAX_ROSBAG2_METADATA_BYTES:
        raise BagError(f"{meta}: {size} bytes, more than the {MAX_ROSBAG2_METADATA_BYTES} a rosbag2 "
                       "metadata file is read up to")
    text = meta.read_text(encoding="utf-8", errors="replace")
    found = _YAML_ALIAS.search("\n".join(line.split(" #")[0] for line in text.splitlines()))
    if found:
        raise BagError(f"{meta}: YAML anchors or aliases ({found.group(0).strip()!r}) are not accepted in rosbag2 metadata")


def _rosbag2_messages(path: Path, topics: Sequence[str] | None) -> Iterator[RawMessage]:
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    _check_rosbag2_metadata(path)
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if topics is None or c.topic in topics]
            if not connections:  # rosbags reads every connection when given none: no wanted topic, no messages
                return
            for connection, timestamp, data in reader.messages(connections=connections):
                yield RawMessage(connection.topic, connection.msgtype, timestamp, bytes(data), connection.msgdef.data, str(path))
    except (ReaderError, McapError, CRCValidationError, OSError) as exc:
        raise BagError(_rosbag2_problem(path, exc)) from exc


def _rosbag2_problem(path: Path, exc: BaseException) -> str:
    """What is wrong with a rosbag2 folder, and how to recover a crashed recording's storage file."""
    storage = sorted(p for p in path.glob("*.mcap") if p.is_file())
    hint = ""
    if storage:  # what a crashed `ros2 bag record` leaves: metadata that does not match a truncated file
        hint = (f"; if the recording crashed, recover its storage file: fan_ros bag recover {storage[0]} "
                f"-o RECOVERED.mcap")
    cause = " ".join(str(exc).split())  # one line (YAML errors span several)
    return f"{path}: cannot read rosbag2 directory ({cause}){hint}"


def read_messages(
    path: str | os.PathLike[str], topics: Sequence[str] | None = None, *, ordered: bool = True
) -> Iterator[RawMessage]:
    """Messages of `topics` (all when None) of one bag, in log-time order, or in file order (faster for
    .mcap files) when `ordered` is False and the caller does not depend on order."""
    path = Path(path)
    if _is_rosbag2_dir(path):
        yield from _rosbag2_messages(path, topics)
    elif path.is_file():
        yield from _mcap_messages(path, topics, ordered)
    else:
        raise BagError(f"{path}: neither an .mcap file nor a rosbag2 directory")


def decode(message: RawMessage) -> Any:
    """The rosbags message object of a raw message; foreign types are learned from the embedded schema."""
    store = fan_typestore()
    if message.typename not in store.fielddefs:
        if not message.schema:
            raise MessageTypeError(f"{message.source}: topic {message.topic} has unknown type {message.typename!r} and no schema")
        register_schema(store, message.typename, message.schema, message.source)
    try:
        return deserialize_cdr(store, message.data, message.typename)
    except Exception as exc:  # a damaged payload; name where it is
        raise MessageTypeError(
            f"{message.source}: cannot decode a {message.typename} on {message.topic} at t={message.log_time_ns} ns ({exc})"
        ) from exc


def _metadata_dict(record: Metadata) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in record.metadata.items():
        try:
            out[key] = json.loads(value)
        except (json.JSONDecodeError, TypeError):
            out[key] = value
    return out


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    path = Path(path)
    if _is_rosbag2_dir(path):
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2.errors import ReaderError

        _check_rosbag2_metadata(path)
        try:
            with Reader(path) as reader:
                topics = {c.topic: TopicInfo(c.topic, c.msgtype, c.msgcount) for c in reader.connections}
                # rosbags' Reader keeps its storage files private: the folder's files other than metadata.yaml
                files = sorted(str(p) for p in path.iterdir() if p.is_file() and p.name != "metadata.yaml")
                return BagInfo(str(path), files, topics, reader.start_time, reader.end_time)
        except (ReaderError, McapError, CRCValidationError, OSError) as exc:
            raise BagError(_rosbag2_problem(path, exc)) from exc
    if path.is_dir():
        raise BagError(f"{path}: a folder without a metadata.yaml file, so neither an .mcap file nor a rosbag2 directory")
    check_complete(path)
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
            metadata = {m.name: _metadata_dict(m) for m in reader.iter_metadata()}
        except (McapError, OSError, ValueError, KeyError, struct.error) as exc:  # (UnicodeDecodeError is a ValueError)
            cause = ("its footer or summary points outside the file" if isinstance(exc, OSError)
                     else str(exc) or type(exc).__name__)
            raise BagError(f"{path}: damaged MCAP file ({cause}); try: fan_ros bag recover {path} -o RECOVERED.mcap") from exc
    if summary is None or summary.statistics is None:
        raise BagError(f"{path}: MCAP file has no summary section; rewrite it with: fan_ros bag recover {path} -o OUT.mcap")
    stats = summary.statistics
    topics: dict[str, TopicInfo] = {}
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        count = stats.channel_message_counts.get(channel_id, 0)
        prior = topics.get(channel.topic)
        topics[channel.topic] = TopicInfo(channel.topic, schema.name if schema else "", count + (prior.count if prior else 0))
    start = stats.message_start_time if stats.message_count else None
    end = stats.message_end_time if stats.message_count else None
    return BagInfo(str(path), [str(path)], topics, start, end, metadata)


@dataclass(frozen=True)
class RecoveryReport:
    source: str
    output: str
    messages: int
    topics: dict[str, int]
    last_log_time_ns: int | None
    stopped_by: str


class _WriteFailed(Exception):
    """Writing recover's output failed; told apart from a torn source, which only ends the recovery."""

    def __init__(self, cause: OSError) -> None:
        super().__init__(str(cause))
        self.cause = cause


class _GuardedOutput:
    """The output file, its write errors raised as _WriteFailed."""

    def __init__(self, f: Any) -> None:
        self._f = f

    def write(self, data: Any) -> int:
        try:
            return self._f.write(data)
        except OSError as exc:
            raise _WriteFailed(exc) from exc

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def recover(source: str | os.PathLike[str], output: str | os.PathLike[str]) -> RecoveryReport:
    """Rewrite every complete, CRC-valid chunk of a (possibly truncated) MCAP file into a valid file."""
    source, output = Path(source), Path(output)
    if not source.is_file():
        inside = sorted(source.glob("*.mcap")) if source.is_dir() else []
        raise BagError(f"{source}: not an MCAP file" + (f"; recover the file inside it, e.g. {inside[0]}" if inside else ""))
    if output.exists():
        raise BagError(f"{output}: exists already; choose another output path")
    if source.resolve() == output.resolve():
        raise BagError(f"{source}: recover into a new file, not onto the damaged one")
    try:
        with open(source, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagError(f"{source}: cannot read ({exc.strerror or exc})") from exc
    if head != MCAP_MAGIC:  # nothing to recover: refuse before an output file is made
        raise BagError(f"{source}: not an MCAP file (bad magic {head!r}); nothing to recover")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    pending_channels: dict[int, Channel] = {}
    topics: dict[str, int] = {}
    count = 0
    last: int | None = None
    stopped_by = "end of file"
    try:
        out = open(output, "xb")  # exclusive: never replaces a file made since the check above
    except OSError as exc:
        raise BagError(f"{output}: cannot create it ({exc.strerror or exc})") from exc
    with open(source, "rb") as f, out:
        writer = Writer(_GuardedOutput(out), compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="fan_ros bag recover")
        def records():
            """The file's records in order, each chunk's decompressed within the budget (bagio.budget) and
            CRC-checked here rather than by the mcap library, which would inflate it to whatever it claims."""
            for record in StreamReader(f, validate_crcs=True, emit_chunks=True).records:
                if not isinstance(record, Chunk):
                    yield record
                    continue
                data = decompress_chunk(source, record.compression, record.data, record.uncompressed_size)
                if record.uncompressed_crc != 0 and zlib.crc32(data) != record.uncompressed_crc:
                    raise McapError(f"a chunk's CRC {zlib.crc32(data):#010x} is not the {record.uncompressed_crc:#010x} it states")
                # the library splits the records of the chunk, decompressed already
                yield from breakup_chunk(dataclasses.replace(record, compression="", data=data))

        try:
            for record in records():
                if isinstance(record, Schema):
                    if record.id not in schemas:
                        schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    pending_channels[record.id] = record
                elif isinstance(record, Message):
                    if record.channel_id not in channels:
                        ch = pending_channels[record.channel_id]
                        channels[record.channel_id] = writer.register_channel(
                            ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0), ch.metadata
                        )
                    writer.add_message(channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence)
                    topic = pending_channels[record.channel_id].topic
                    topics[topic] = topics.get(topic, 0) + 1
                    count += 1
                    last = record.log_time if last is None else max(last, record.log_time)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
        except (McapError, EOFError, ValueError, KeyError) as exc:
            stopped_by = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        except _WriteFailed as failed:  # the output could not be written (a full disk): no half file is left
            out.close()
            output.unlink(missing_ok=True)
            raise BagError(f"{output}: cannot write it ({failed.cause.strerror or failed.cause}); nothing was kept") from None
        except Exception as exc:  # a torn record can fail in many ways; everything before it is kept
            stopped_by = f"{type(exc).__name__}: {exc}"
        try:
            writer.finish()
            out.flush()
        except (_WriteFailed, OSError) as exc:
            cause = exc.cause if isinstance(exc, _WriteFailed) else exc
            out.close()
            output.unlink(missing_ok=True)
            raise BagError(f"{output}: cannot write it ({cause.strerror or cause}); nothing was kept") from None
    return RecoveryReport(str(source), str(output), count, topics, last, stopped_by)
