"""Reading a JSON file with errors that name the file and the cause (stdlib only)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .errors import FanError

__all__ = ["read_json", "write_text_atomic", "write_json_atomic"]


def read_json(path: str | os.PathLike[str], error: type[FanError] = FanError, *, missing: str = "no such file") -> Any:
    """The parsed contents of `path`; a missing, unreadable or malformed file raises `error`
    ("PATH: <missing>", "PATH: cannot read (...)", "PATH: not valid JSON (...)")."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from exc


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Replace `path` with `text` so a crash leaves either the old file or the new one, never half of it:
    write a temporary file beside it, fsync, rename."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(partial, path)
    return path


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """`data` as indented JSON, written with write_text_atomic."""
    return write_text_atomic(path, json.dumps(data, indent=1) + "\n")
