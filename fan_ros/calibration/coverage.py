"""Coverage: what the calibration set covers while it is recorded (`LiveCoverage`: per dimension the interval of
actions and states seen so far and the share of each joint's range the states passed through), and what a
coordinate system covers of other data (`outside_share`: how often normalized values leave [-1, 1];
`amplification`: how much a protocol's statistics amplify motions relative to FAN's q(C)).

The amplification of dimension d under statistics P relative to q(C) is width_C[d] / width_P[d]: percentile
mapping scales a physical variation inversely with the interval width, so a narrower q(D_1) turns the same
motion into a proportionally larger normalized target (the paper's 12.0x / 34.7x figures)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import NonFiniteError
from ..core.normalizer import DEGENERATE_WIDTH
from ..core.stats_file import NormStats

__all__ = ["LiveCoverage", "RunningInterval", "outside_share", "amplification", "Amplification"]


class RunningInterval:
    """Per dimension, the interval [min, max] of the rows seen so far, and how many rows that was."""

    def __init__(self, dim: int) -> None:
        self.lo, self.hi, self.count = np.full(dim, np.inf), np.full(dim, -np.inf), 0

    def add(self, rows: np.ndarray) -> None:
        if len(rows):
            np.minimum(self.lo, rows.min(axis=0), out=self.lo)
            np.maximum(self.hi, rows.max(axis=0), out=self.hi)
            self.count += len(rows)

    @property
    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) per dim; NaN before the first row."""
        if self.count == 0:
            return np.full(self.lo.shape, np.nan), np.full(self.hi.shape, np.nan)
        return self.lo.copy(), self.hi.copy()


class LiveCoverage:
    """Per dimension: the interval of the actions and states seen so far, and the share of each joint's
    position range [lower, upper] (the embodiment's limits) that the states covered.

    The share is that of the interval [min, max] of the states, clipped to the limits: a calibration arm
    moves continuously, so every position between its extremes was passed through.
    """

    def __init__(self, embodiment: Embodiment) -> None:
        self.embodiment, self.names = embodiment, embodiment.names
        self._lower, self._upper = embodiment.lower_limits, embodiment.upper_limits
        self.actions, self.states = RunningInterval(embodiment.dim), RunningInterval(embodiment.dim)

    def _rows(self, values: np.ndarray, what: str) -> np.ndarray:
        rows = np.atleast_2d(self.embodiment.check_vector(values, what))
        if not np.all(np.isfinite(rows)):
            raise NonFiniteError(f"{what}: non-finite value in {[n for n, ok in zip(self.names, np.isfinite(rows).all(0)) if not ok]}")
        return rows

    def add_actions(self, values: np.ndarray) -> None:
        self.actions.add(self._rows(values, "coverage action"))

    def add_states(self, values: np.ndarray) -> None:
        self.states.add(self._rows(values, "coverage state"))

    @property
    def action_count(self) -> int:
        return self.actions.count

    @property
    def state_count(self) -> int:
        return self.states.count

    @property
    def action_interval(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) per dim of the actions so far; NaN before the first."""
        return self.actions.interval

    @property
    def state_interval(self) -> tuple[np.ndarray, np.ndarray]:
        return self.states.interval

    @property
    def range_share(self) -> np.ndarray:
        """Per dim, the share in [0, 1] of [lower, upper] that the states covered; 0 before the first."""
        if self.states.count == 0:
            return np.zeros(len(self.names))
        lo = np.clip(self.states.lo, self._lower, self._upper)
        hi = np.clip(self.states.hi, self._lower, self._upper)
        return (hi - lo) / (self._upper - self._lower)

    def summary(self) -> dict[str, Any]:
        """JSON-ready, per dim: range share and the state and action intervals (None before any sample)."""
        a_lo, a_hi = self.action_interval
        s_lo, s_hi = self.state_interval
        share = self.range_share

        def pair(lo: float, hi: float) -> list[float] | None:
            return None if math.isnan(lo) else [float(lo), float(hi)]

        return {
            "action_samples": self.action_count,
            "state_samples": self.state_count,
            "range_share_basis": "interval [min, max] of the states within the embodiment's joint limits",
            "dims": {
                name: {
                    "range_share": float(share[d]),
                    "state_interval": pair(s_lo[d], s_hi[d]),
                    "action_interval": pair(a_lo[d], a_hi[d]),
                    "limits": [float(self._lower[d]), float(self._upper[d])],
                }
                for d, name in enumerate(self.names)
            },
        }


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
