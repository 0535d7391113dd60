"""Errors of bag reading and writing; each names the file (and topic) and the cause."""

from __future__ import annotations

from ..core.errors import FanError

__all__ = ["BagError", "TruncatedBagError", "TopicError", "MessageTypeError"]


class BagError(FanError, OSError):
    """A bag cannot be opened, read or written."""


class TruncatedBagError(BagError):
    """The file ends before the MCAP footer: a recorder crashed or the copy is incomplete."""

    def __init__(self, path: str, detail: str = "") -> None:
        super().__init__(
            f"{path}: truncated MCAP file (no footer{'; ' + detail if detail else ''}); "
            f"the recorder probably crashed. Recover every complete chunk with: fan_ros bag recover {path} -o RECOVERED.mcap"
        )
        self.path = path


class TopicError(BagError, KeyError):
    """A topic that was asked for is absent, or the choice of topic is ambiguous."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class MessageTypeError(BagError, TypeError):
    """A topic carries a message type that this tool cannot use, or a message with the wrong layout."""
