"""Progress on long work: a tqdm bar on a terminal, a plain line every few seconds when output is piped.

`Progress(desc, total, unit)` is a context manager: `update(n, **fields)` advances it (fields such as a loss are
shown beside the count). On a terminal (stderr is a tty) it is a tqdm bar; otherwise (a pipe, a log file, CI) it
writes a line such as `training: 1200/4000 steps (30%), loss 0.0012, 14 s elapsed, ~33 s left` to stderr at the
first update, at least every `every_s` seconds after, and at the end, so a piped run never goes quiet.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any, Callable

from tqdm import tqdm

__all__ = ["Progress", "progress_bar", "PIPED_EVERY_S"]

#: A piped run prints a progress line at least this often (seconds).
PIPED_EVERY_S = 10.0


def progress_bar(desc: str, unit: str = "it", total: int | None = None) -> tqdm:
    """A bar on stderr; disabled (its methods do nothing) when stderr is not a terminal."""
    return tqdm(desc=desc, total=total, unit=unit, file=sys.stderr, disable=None, leave=False)


def _format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


class Progress:
    """A bar on a terminal, lines when piped (see the module docstring)."""

    def __init__(self, desc: str, total: int | float, unit: str = "it", *, every_s: float = PIPED_EVERY_S,
                 stream: IO[str] | None = None, terminal: bool | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.desc, self.total, self.unit, self.every_s, self.clock = desc, total, unit, float(every_s), clock
        self.stream = stream if stream is not None else sys.stderr
        is_terminal = terminal if terminal is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        self.done: float = 0
        self.fields: dict[str, Any] = {}
        self.started = clock()
        self.last_line: float | None = None
        self.closed = False
        self.bar = tqdm(desc=desc, total=total, unit=unit, file=self.stream, leave=False) if is_terminal else None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def update(self, n: float = 1, **fields: Any) -> None:
        if self.closed:
            return
        self.done += n
        self.fields.update(fields)
        if self.bar is not None:
            self.bar.update(n)
            if fields:
                self.bar.set_postfix({k: _format_value(v) for k, v in self.fields.items()}, refresh=False)
            return
        now = self.clock()
        if self.last_line is None or now - self.last_line >= self.every_s:
            self._line(now)

    def set(self, done: float, **fields: Any) -> None:
        """Move to an absolute count (e.g. seconds of a routine played so far)."""
        self.update(done - self.done, **fields)

    def line(self) -> str:
        """What a piped run prints now."""
        elapsed = self.clock() - self.started
        share = f" ({100 * self.done / self.total:.0f}%)" if self.total else ""
        count = f"{self.done:g}/{self.total:g} {self.unit}{share}"
        extra = "".join(f", {k} {_format_value(v)}" for k, v in self.fields.items())
        left = ""
        if self.total and 0.01 * self.total <= self.done < self.total:  # (the first steps carry the set-up)
            left = f", ~{elapsed * (self.total - self.done) / self.done:.0f} s left"
        return f"{self.desc}: {count}{extra}, {elapsed:.0f} s elapsed{left}"

    def _line(self, now: float) -> None:
        self.last_line = now
        print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.bar is not None:
            self.bar.close()
        elif self.last_line is not None or self.done:
            self._line(self.clock())
