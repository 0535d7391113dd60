"""How a `fan_ros` subcommand is declared: the function that runs it documents it. Its docstring's first line is
the help line, the paragraphs after it the description, and an `examples:` block the command lines shown under
`--help`, as typed."""

from __future__ import annotations

import argparse
import inspect
from typing import Callable

from .errors import CommandDefinitionError

__all__ = ["add_command"]


def add_command(sub: argparse._SubParsersAction, name: str, run: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """Add subcommand `name` to `sub`, run by `run(args)` and documented by its docstring."""
    doc = inspect.cleandoc(run.__doc__ or "")
    if not doc:
        raise CommandDefinitionError(f"fan_ros {name}: {run.__name__} has no docstring to document the command with")
    summary, _, rest = doc.partition("\n")
    description, marker, examples = rest.strip().partition("examples:")
    parser = sub.add_parser(name, help=summary.strip(), description=description.strip() or None,
                            epilog=(marker + examples) if marker else None,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.set_defaults(func=run)
    return parser
