"""What the bridge does with a joint command, without ROS: map its positions onto an arm's targets by name, and
count what it received, refused and clamped for the diagnostics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import CommandError
from .world import JOINT_NAMES

__all__ = ["targets_from_command", "clamped_joints", "ArmCommandCounters"]


def targets_from_command(names: Sequence[str], positions: Sequence[float], current: np.ndarray) -> np.ndarray:
    """`current` (an arm's targets, JOINT_NAMES order) with the named positions replaced: a command may name a
    subset; the rest keep their targets. Refuses (CommandError) what the driver would: unknown, duplicate or no
    names, names and positions of different lengths, a non-finite position."""
    if len(names) != len(positions):
        raise CommandError(f"{len(names)} names but {len(positions)} positions")
    if len(set(names)) != len(names):
        raise CommandError(f"duplicate joint names {list(names)}")
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown or not names:
        raise CommandError(f"unknown joint name(s) {unknown} (expected a subset of {list(JOINT_NAMES)})"
                           if unknown else "no joint names")
    targets = np.array(current, dtype=np.float64)
    for name, value in zip(names, positions):
        if not math.isfinite(value):
            raise CommandError(f"non-finite position {value} for {name}")
        targets[JOINT_NAMES.index(name)] = value
    return targets


def clamped_joints(targets: np.ndarray, limits: np.ndarray) -> list[str]:
    """The names of the joints whose targets lie outside `limits` ((7, 2): lower, upper)."""
    return [n for n, v, (lo, hi) in zip(JOINT_NAMES, targets, limits) if not lo <= v <= hi]


@dataclass
class ArmCommandCounters:
    """One arm's command counts since start, and those of the current diagnostics window (reset by `status`)."""

    received: int = 0
    rejected: int = 0
    clamped_commands: int = 0
    clamped_values: int = 0
    window_rejected: int = 0
    window_clamped: int = 0
    last_clamped: list[str] = field(default_factory=list)
    last_error: str = ""

    def refused(self, error: Exception) -> None:
        self.rejected += 1
        self.window_rejected += 1
        self.last_error = str(error)

    def clamped(self, values: int, joints: list[str]) -> None:
        self.clamped_commands += 1
        self.clamped_values += values
        self.window_clamped += 1
        self.last_clamped = joints

    def status(self) -> tuple[str, str]:
        """("error" | "warn" | "ok", text) for the window since the last call, which starts a new window."""
        if self.window_rejected:
            level, text = "error", f"{self.window_rejected} command(s) rejected: {self.last_error}"
        elif self.window_clamped:
            level, text = "warn", f"{self.window_clamped} command(s) clamped to the joint limits"
        else:
            level, text = "ok", "ok"
        self.window_rejected = self.window_clamped = 0
        return level, text
