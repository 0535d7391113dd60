"""Errors of the `fan_ros` command itself (the packages' own errors pass through it unchanged). `fan_ros` prints
every FanError as one line and exits 2."""

from __future__ import annotations

from ..core.errors import FanError

__all__ = ["UsageError", "CommandDefinitionError"]


class UsageError(FanError, ValueError):
    """An option, argument or input the command cannot work with; the message names it and the cause."""


class CommandDefinitionError(FanError, TypeError):
    """A subcommand declared without what it needs (its docstring documents it): a fan_ros bug, not a user's."""
