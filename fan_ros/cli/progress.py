"""Progress on long work: a tqdm bar on a terminal, nothing when output is piped."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["progress_bar"]


def progress_bar(desc: str, unit: str = "it", total: int | None = None) -> tqdm:
    """A bar on stderr; disabled (its methods do nothing) when stderr is not a terminal."""
    return tqdm(desc=desc, total=total, unit=unit, file=sys.stderr, disable=None, leave=False)
