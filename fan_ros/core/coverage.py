"""Coverage of a coordinate system: how often data leaves [-1, 1], and how much a protocol amplifies.

The amplification of dimension d under statistics P relative to FAN's q(C) is width_C[d] / width_P[d]:
percentile mapping scales a physical variation inversely with the interval width, so a narrower q(D_1) turns
the same motion into a proportionally larger normalized target (the paper's 12.0x / 34.7x figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .normalizer import DEGENERATE_WIDTH
from .stats_file import NormStats

__all__ = ["outside_share", "amplification", "Amplification"]


def outside_share(stats: NormStats, actions: np.ndarray, key: str = "action") -> tuple[float, np.ndarray]:
    """Share of samples (any dim) and per-dim share of values whose normalized value leaves [-1, 1]."""
    normalized = stats.normalizer(key, warn=False).normalize(actions)
    outside = np.abs(normalized) > 1.0
    return float(np.mean(outside)), outside.mean(axis=0)


@dataclass(frozen=True)
class Amplification:
    names: tuple[str, ...]
    ratio: np.ndarray  # width_reference / width_stats; NaN where either interval is degenerate
    degenerate: tuple[str, ...]

    @property
    def max(self) -> float:
        finite = self.ratio[np.isfinite(self.ratio)]
        return float(finite.max()) if finite.size else float("nan")

    @property
    def argmax(self) -> str:
        finite = np.where(np.isfinite(self.ratio), self.ratio, -np.inf)
        return self.names[int(np.argmax(finite))]


def amplification(stats: NormStats, reference: NormStats, key: str = "action") -> Amplification:
    """Per-dim width ratio reference / stats; dims degenerate in either are reported and left out (NaN)."""
    width = stats.key(key).width
    ref_width = reference.key(key).width
    degenerate = (width < DEGENERATE_WIDTH) | (ref_width < DEGENERATE_WIDTH)
    ratio = np.where(degenerate, np.nan, ref_width / np.where(degenerate, 1.0, width))
    names = stats.key(key).names
    return Amplification(names, ratio, tuple(n for n, d in zip(names, degenerate) if d))
