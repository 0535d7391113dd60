"""Reading a JSON file with errors that name the file and the cause (stdlib only)."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

from .errors import FanError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "parse_json", "read_json", "write_text_atomic", "write_json_atomic"]

#: The largest JSON document read (a stats file is a few kB, a study's results a few MB): a larger one, or a
#: device or FIFO posing as one, is refused instead of filling memory or blocking forever.
MAX_JSON_BYTES = 64 * 2**20
#: The deepest nesting accepted (the project's files nest fewer than 10 levels). A document that parses but
#: nests close to Python's recursion limit would fail later, in whatever writes or hashes it again.
MAX_JSON_DEPTH = 100


def _too_deep(value: Any, limit: int) -> bool:
    """Whether lists/objects nest more than `limit` levels (iterative: no recursion on hostile input)."""
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if depth > limit:
            return True
        children = item.values() if isinstance(item, dict) else item
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return False


def parse_json(text: str | bytes, what: str, error: type[FanError] = FanError, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """json.loads with the failures a hostile input can cause (too large, malformed, a key twice in one object,
    nested deeper than MAX_JSON_DEPTH or the parser's recursion limit) as `error`("WHAT: ...")."""
    if len(text) > max_bytes:
        raise error(f"{what}: {len(text)} bytes of JSON, more than the {max_bytes} accepted")
    def unique_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        # with a key twice, readers disagree on which value counts (Python's json keeps the last, others the
        # first), so a file could mean one thing here and another elsewhere
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise error(f"{what}: key {key!r} appears twice in one JSON object (readers disagree on which one "
                            "counts); refusing it")
            out[key] = value
        return out

    try:
        value = json.loads(text, object_pairs_hook=unique_object)
    except error:
        raise  # a key twice, from unique_object
    except json.JSONDecodeError as exc:
        raise error(f"{what}: not valid JSON ({exc})") from exc
    except RecursionError:
        raise error(f"{what}: JSON nested too deeply to parse") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise error(f"{what}: not valid JSON ({exc})") from exc
    if isinstance(value, (dict, list)) and _too_deep(value, MAX_JSON_DEPTH):
        raise error(f"{what}: JSON nested too deeply (more than {MAX_JSON_DEPTH} levels)")
    return value


def read_json(path: str | os.PathLike[str], error: type[FanError] = FanError, *, missing: str = "no such file") -> Any:
    """The parsed contents of `path`; a missing, unreadable, not regular (a FIFO, a device), oversized or
    malformed file raises `error` ("PATH: <missing>", "PATH: cannot read (...)", "PATH: not valid JSON (...)")."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc})") from exc
    if not stat.S_ISREG(info.st_mode):
        raise error(f"{path}: not a regular file (a directory, device or FIFO); refusing to read it")
    if info.st_size > MAX_JSON_BYTES:
        raise error(f"{path}: {info.st_size} bytes, more than the {MAX_JSON_BYTES} accepted for a JSON file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read ({exc})") from exc
    return parse_json(text, str(path), error)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Replace `path` with `text` so a crash leaves either the old file or the new one, never half of it:
    write a temporary file beside it, fsync, rename. The temporary file is new (O_EXCL, never through a link
    planted at its name: a symlink there had its target overwritten) and removed when anything fails (a full
    disk left `.partial` files behind)."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    if partial.is_symlink() or partial.is_file():  # an earlier crash's leftover (or a planted link): not followed
        partial.unlink()
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """`data` as indented JSON, written with write_text_atomic."""
    return write_text_atomic(path, json.dumps(data, indent=1) + "\n")
