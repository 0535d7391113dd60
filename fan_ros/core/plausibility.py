"""What a statistics file must mean, beyond what its hashes prove: the hashes show a file is the one frozen,
not that its numbers could come from a robot (a forger can reseal both; neither is a secret). A file whose
numbers contradict each other or the embodiment is refused wherever it would be used (`stats verify`, the
deploy pipeline, the stats server); one that is merely unusual is flagged.

Refused: no samples behind the numbers (count 0), a mean outside [min, max], quantiles outside [min, max]
(for FAN-exp the quantiles before its expansion: the factor its provenance names, or the ablation's 2.5), numbers no joint could
produce (beyond +/- ABSURD), and, with the embodiment, a width over WIDTH_REFUSED times the joint's range.
Flagged: with the embodiment, a width over WIDTH_FLAGGED times the range, or state quantiles beyond the joint
limits by more than a tenth of the range."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .embodiment import Embodiment
from .protocols import EXPANSION_FACTOR
from .statistics import KeyStats

__all__ = ["Plausibility", "stats_problems", "ABSURD", "WIDTH_FLAGGED", "WIDTH_REFUSED"]

#: No joint position, delta or gripper opening is near this (radians, metres); a number past it is a forgery.
ABSURD = 1e4
#: A unit interval this many times a joint's range (FAN-exp's 2.5 x a calibration is the widest any protocol
#: makes) compresses every motion into a sliver: flagged (data in other units, degrees for radians at 57x,
#: are flagged too), and refused past WIDTH_REFUSED, where no units explain it.
WIDTH_FLAGGED = 3.0
WIDTH_REFUSED = 100.0


@dataclass
class Plausibility:
    refused: list[str] = field(default_factory=list)
    flagged: list[str] = field(default_factory=list)

    def summary(self, limit: int = 3) -> str:
        shown = "; ".join(self.refused[:limit])
        more = len(self.refused) - limit
        return shown + (f"; and {more} more" if more > 0 else "")


def _dims(names: tuple[str, ...], mask: np.ndarray) -> list[str]:
    return [names[i] for i in np.flatnonzero(mask)]


def _key_problems(key: str, s: KeyStats, expansion: float, out: Plausibility) -> bool:
    """Adds what contradicts itself in one key's numbers to `out`; False when they are past all judging."""
    tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(s.min), np.abs(s.max)))
    if s.count <= 0:
        out.refused.append(f"{key}: count {s.count}: no samples behind these numbers")
    absurd = np.zeros(len(s.names), dtype=bool)
    for name in ("q01", "q99", "mean", "std", "min", "max"):
        absurd |= np.abs(getattr(s, name)) > ABSURD
    if absurd.any():
        out.refused.append(f"{key}: values beyond +/-{ABSURD:g} for {_dims(s.names, absurd)} (no joint moves so far)")
        return False  # (the checks below would only repeat it, or overflow)
    outside = (s.mean < s.min - tol) | (s.mean > s.max + tol)
    if outside.any():
        out.refused.append(f"{key}: mean outside [min, max] for {_dims(s.names, outside)}")
    mid, half = 0.5 * (s.q01 + s.q99), 0.5 * (s.q99 - s.q01) / expansion
    outside = (mid - half < s.min - tol) | (mid + half > s.max + tol)
    if outside.any():
        what = "quantiles" if expansion == 1.0 else f"quantiles before the {expansion:g}x expansion"
        out.refused.append(f"{key}: {what} outside [min, max] for {_dims(s.names, outside)}")
    return True


def _embodiment_problems(key: str, s: KeyStats, embodiment: Embodiment, out: Plausibility) -> None:
    if tuple(s.names) != embodiment.names:
        return  # (a naming mismatch is refused by name where it matters)
    lower, upper = embodiment.lower_limits, embodiment.upper_limits
    span = upper - lower
    width = s.q99 - s.q01
    too_wide = width > WIDTH_REFUSED * span
    if too_wide.any():
        out.refused.append(f"{key}: q99 - q01 over {WIDTH_REFUSED:g}x the joint range for {_dims(s.names, too_wide)}")
    wide = (width > WIDTH_FLAGGED * span) & ~too_wide
    if wide.any():
        out.flagged.append(f"{key}: q99 - q01 over {WIDTH_FLAGGED:g}x the joint range for {_dims(s.names, wide)} "
                           "(every motion becomes a sliver of [-1, 1])")
    if key == "state":
        beyond = (s.q01 < lower - 0.1 * span) | (s.q99 > upper + 0.1 * span)
        if beyond.any():
            out.flagged.append(f"state: quantiles beyond the joint limits for {_dims(s.names, beyond)}")


def stats_problems(stats: Any, embodiment: Embodiment | None = None) -> Plausibility:
    """What is implausible about `stats` (a NormStats), for `embodiment` if given."""
    out = Plausibility()
    try:  # (a FAN-exp file that does not say its factor may be the ablation's own, EXPANSION_FACTOR)
        expansion = float(stats.provenance.get("expansion", EXPANSION_FACTOR)) if stats.protocol == "FAN-exp" else 1.0
    except (TypeError, ValueError):
        expansion = float("nan")
    if not (np.isfinite(expansion) and 1.0 <= expansion <= 100.0):
        out.refused.append(f"provenance 'expansion' {stats.provenance.get('expansion')!r} is not a factor in [1, 100]")
        expansion = 1.0
    for key in ("action", "state"):
        s = stats.key(key)
        if _key_problems(key, s, expansion, out) and embodiment is not None:
            _embodiment_problems(key, s, embodiment, out)
    return out
