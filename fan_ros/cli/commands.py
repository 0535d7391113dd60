"""How a `fan_ros` subcommand is declared: the function that runs it documents it. Its docstring's first line is
the help line, the paragraphs after it the description, and an `examples:` block the command lines shown under
`--help`, as typed. Notes that belong after the options (what an option's value means, where an output goes)
follow a line `after the options:` of its own: that line is not shown, the text under it is, after the options
and before the examples, as typed."""

from __future__ import annotations

import argparse
import inspect
import re
from typing import Callable

from .errors import CommandDefinitionError

__all__ = ["add_command"]

#: The docstring line where the text shown after the options begins: an `examples:` (or `example:`) heading,
#: shown, or the line `after the options:`, not shown.
_EPILOG_START = re.compile(r"^(?:(examples?:)|after the options:)[ \t]*$", re.MULTILINE)


def add_command(sub: argparse._SubParsersAction, name: str, run: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """Add subcommand `name` to `sub`, run by `run(args)` and documented by its docstring."""
    doc = inspect.cleandoc(run.__doc__ or "")
    if not doc:
        raise CommandDefinitionError(f"fan_ros {name}: {run.__name__} has no docstring to document the command with")
    summary, _, rest = doc.partition("\n")
    start = _EPILOG_START.search(rest)
    if start is None:
        description, epilog = rest, ""
    else:  # an examples heading is shown, the `after the options:` line is not
        description, epilog = rest[:start.start()], rest[start.start() if start.group(1) else start.end():]
    parser = sub.add_parser(name, help=summary.strip(), description=description.strip() or None,
                            epilog=epilog.strip() or None, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.set_defaults(func=run)
    return parser
