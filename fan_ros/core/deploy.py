"""Deployment: normalized policy output -> physical hybrid action -> safe joint targets.

One definition, used by the policy node and by offline evaluation alike:
    state -> normalize(state)                      (policy input)
    normalized action -> denormalize -> clamp      (policy output -> command)
Safety: the statistics must be plausible (core.plausibility), the output and the targets finite (else the
caller holds position); delta joints are clamped to the
embodiment's per-step maximum, targets to the joint limits, grippers to their opening range; single-arm tasks
keep the inactive arm still. Every clamp is counted per dimension, and so is every normalized output outside
[-1, 1] (saturation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .embodiment import Embodiment
from .errors import DimensionError, NonFiniteError, StatsFileError
from .plausibility import stats_problems
from .stats_file import NormStats

__all__ = ["ActionPipeline", "Command", "SafetyCounters"]


@dataclass(frozen=True)
class Command:
    """What one control tick sends: absolute joint targets, the physical action actually applied, and why."""

    targets: np.ndarray  # (D,) absolute joint positions and gripper openings
    action: np.ndarray  # (D,) the hybrid action after clamping (what was really sent, relative to measured)
    requested: np.ndarray  # (D,) the denormalized action before clamping
    clamped: np.ndarray  # (D,) bool, where a limit changed the value
    saturated: np.ndarray  # (D,) bool, where the normalized output left [-1, 1]


@dataclass
class SafetyCounters:
    """Running per-dimension counts for diagnostics."""

    dim: int
    ticks: int = 0
    clamped: np.ndarray = field(init=False)
    saturated: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.clamped = np.zeros(self.dim, dtype=np.int64)
        self.saturated = np.zeros(self.dim, dtype=np.int64)

    def add(self, command: Command) -> None:
        self.ticks += 1
        self.clamped += command.clamped
        self.saturated += command.saturated

    def saturation_share(self) -> np.ndarray:
        return self.saturated / max(self.ticks, 1)


class ActionPipeline:
    """normalize -> policy -> denormalize -> clamp, under one frozen coordinate system."""

    def __init__(self, stats: NormStats, embodiment: Embodiment, *, single_arm: bool = False) -> None:
        embodiment.check_names(stats.action.names, "action statistics")
        embodiment.check_names(stats.state.names, "state statistics")
        implausible = stats_problems(stats, embodiment)
        if implausible.refused:
            raise StatsFileError(f"statistics {stats.fingerprint} cannot be acted under: {implausible.summary()}")
        self.stats = stats
        self.embodiment = embodiment
        self.single_arm = single_arm
        self.state_normalizer = stats.normalizer("state", warn=False)
        self.action_normalizer = stats.normalizer("action", warn=False)
        self.gripper = embodiment.gripper_mask
        self.lower = embodiment.lower_limits
        self.upper = embodiment.upper_limits
        self.max_delta = embodiment.max_joint_delta_per_step

    @property
    def fingerprint(self) -> str:
        return self.stats.fingerprint

    def normalize_state(self, state: np.ndarray) -> np.ndarray:
        return self.state_normalizer.normalize(self.embodiment.check_vector(state, "state"))

    def normalize_targets(self, targets: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Absolute joint targets and gripper openings (one step of an absolute-action server's chunk) as the
        normalized hybrid action that reaches them from `measured`, the state of the tick the step runs on."""
        targets = self.embodiment.check_vector(targets, "joint targets")
        return self.action_normalizer.normalize(self.embodiment.hybrid_action(targets, measured))

    def command(self, normalized_action: np.ndarray, measured: np.ndarray) -> Command:
        """Turn one normalized 14-D policy output into safe targets; raises NonFiniteError (hold!) on NaN/Inf."""
        normalized_action = np.asarray(normalized_action, dtype=np.float64)
        if normalized_action.shape != (self.embodiment.dim,):
            raise DimensionError(f"policy output has shape {normalized_action.shape}; expected ({self.embodiment.dim},)")
        measured = self.embodiment.check_vector(measured, "measured state")
        if not np.all(np.isfinite(measured)):
            raise NonFiniteError("measured state is not finite")
        requested = self.action_normalizer.denormalize(normalized_action)  # raises NonFiniteError on NaN/Inf
        saturated = np.abs(normalized_action) > 1.0
        action = requested.copy()
        if self.single_arm:
            action = self.embodiment.clamp_single_arm(action)
        delta = ~self.gripper
        action[delta] = np.clip(action[delta], -self.max_delta, self.max_delta)
        targets = self.embodiment.joint_targets(action, measured)
        targets = self.embodiment.within_limits(targets)
        if self.single_arm:  # the inactive arm stays exactly where it is, gripper included
            inactive = ~self.embodiment.single_arm_mask
            targets[inactive] = np.clip(measured[inactive], self.lower[inactive], self.upper[inactive])
        if not np.all(np.isfinite(targets)):  # never a NaN joint command, whatever the statistics did
            bad = [self.embodiment.names[i] for i in np.flatnonzero(~np.isfinite(targets))]
            raise NonFiniteError(f"joint targets not finite for {bad}")
        applied = self.embodiment.hybrid_action(targets, measured)
        clamped = ~np.isclose(applied, requested, rtol=0.0, atol=1e-12)
        if self.single_arm:
            clamped &= self.embodiment.single_arm_mask  # holding the inactive arm is the rule, not a clamp
        return Command(targets, applied, requested, clamped, saturated)

    def hold(self, measured: np.ndarray) -> np.ndarray:
        """Targets that keep the robot where it is."""
        return self.embodiment.within_limits(measured)
