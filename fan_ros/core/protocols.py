"""The paper's normalization protocols behind one question: at stage k, which statistics normalize
current-task data, replay data and evaluation?

| protocol | current task D_k | replay of task j | evaluation of task j |
|---|---|---|---|
| ANS-I   | q(D_k) | q(D_j) | q(D_j) |
| ANS-II  | q(D_1) | q(D_1) | q(D_1) |
| ANS-III | q(D_k) | q(D_j) | q(D_1) |
| ANS-IV  | q(D_k u B_{k-1}) for all three |||
| FAN     | q(C) for all three |||
| FAN-exp | q(C) with every interval 2.5x wider around its midpoint, for all three |||
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import DimensionError, ProtocolError
from .replay import ReplayBuffer
from .statistics import compute_key_stats
from .stats_file import NormStats

__all__ = ["Protocol", "Episode", "StagePlan", "ProtocolPlanner", "stats_from_episodes", "EXPANSION_FACTOR",
           "statistics_label", "DATASET_LABEL"]

#: Width factor of the FAN-exp coverage ablation.
EXPANSION_FACTOR = 2.5


class Protocol(str, Enum):
    ANS_I = "ANS-I"
    ANS_II = "ANS-II"
    ANS_III = "ANS-III"
    ANS_IV = "ANS-IV"
    FAN = "FAN"
    FAN_EXP = "FAN-exp"

    @classmethod
    def parse(cls, name: "str | Protocol") -> "Protocol":
        if isinstance(name, Protocol):
            return name
        for protocol in cls:
            if protocol.value.lower() == str(name).lower():
                return protocol
        raise ProtocolError(f"unknown protocol {name!r}; choose one of {[p.value for p in cls]}")

    @property
    def needs_calibration(self) -> bool:
        return self in (Protocol.FAN, Protocol.FAN_EXP)


#: The label of statistics computed over recorded data that are not a protocol's (q(D) of what was given).
DATASET_LABEL = "dataset"


def statistics_label(requested: str | None, *, from_calibration: bool, force: bool, source: str) -> str:
    """The label statistics computed over `source` get: `requested` if it is exactly a protocol's label or
    'dataset'; by default FAN for calibration data and 'dataset' otherwise. FAN and FAN-exp come only from
    calibration data (Causality), unless `force`. A label that is a protocol's but for case or blanks ("FAN ",
    "fan") is refused by name rather than let past that rule, as is any other (ProtocolError)."""
    if requested is None:
        return Protocol.FAN.value if from_calibration else DATASET_LABEL
    known = [p.value for p in Protocol] + [DATASET_LABEL]
    if requested not in known:
        near = [k for k in known if k.lower() == str(requested).strip().lower()]
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ProtocolError(f"protocol label {requested!r} is not one of {known}{hint}")
    if Protocol.parse(requested).needs_calibration if requested != DATASET_LABEL else False:
        if not from_calibration and not force:
            raise ProtocolError(f"FAN statistics come only from calibration data, but {source}; "
                                "pass --force to label them FAN anyway")
    return requested


@dataclass(frozen=True)
class Episode:
    """One trajectory: per-step hybrid actions and states (T, D), with where it came from.

    `context` optionally holds further per-action observation features (T_actions, F) that are not
    normalized by the action statistics (in the simulated study: object poses, episode phase); statistics
    never look at it. `images` optionally holds camera frames per action (T_actions, cameras, H, W, 3) uint8,
    for policies with an image encoder; statistics never look at them either."""

    task: str
    actions: np.ndarray
    states: np.ndarray
    source: str = ""
    context: np.ndarray | None = None
    images: np.ndarray | None = None

    def __post_init__(self) -> None:
        actions = np.asarray(self.actions, dtype=np.float64)
        states = np.asarray(self.states, dtype=np.float64)
        if actions.ndim != 2 or states.ndim != 2 or actions.shape[0] == 0:
            raise DimensionError(f"episode of {self.task} ({self.source}): actions and states must be non-empty (T, D)")
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "states", states)
        if self.context is not None:
            context = np.asarray(self.context, dtype=np.float64)
            if context.ndim != 2 or len(context) != len(actions):
                raise DimensionError(f"episode of {self.task} ({self.source}): context must be (T, F) with one row "
                                     f"per action ({len(actions)}), got shape {context.shape}")
            object.__setattr__(self, "context", context)
        if self.images is not None:
            images = np.asarray(self.images)
            if images.dtype != np.uint8 or images.ndim != 5 or len(images) != len(actions) or images.shape[-1] != 3:
                raise DimensionError(f"episode of {self.task} ({self.source}): images must be uint8 (T, cameras, H, W, 3) "
                                     f"with one row per action ({len(actions)}), got {images.dtype} {images.shape}")
            object.__setattr__(self, "images", images)


def stats_from_episodes(
    episodes: Sequence[Episode],
    action_names: Sequence[str],
    state_names: Sequence[str],
    protocol: str,
    provenance: Mapping[str, Any] | None = None,
) -> NormStats:
    """q(D) and the rest of the statistics for a set of episodes (actions and states separately)."""
    if not episodes:
        raise ProtocolError(f"{protocol}: no episodes to estimate statistics from")
    actions = np.concatenate([e.actions for e in episodes])
    states = np.concatenate([e.states for e in episodes])
    return NormStats(
        action=compute_key_stats(actions, action_names, f"{protocol} actions"),
        state=compute_key_stats(states, state_names, f"{protocol} states"),
        protocol=protocol,
        provenance=dict(provenance or {}),
    )


@dataclass(frozen=True)
class StagePlan:
    """The statistics each part of stage k uses. Task indices are 0-based positions in the stream.

    - train: what the current task's samples are normalized with;
    - replay: earlier task -> what its replayed samples are normalized with at this stage;
    - evaluation: task seen so far -> what its policy is evaluated under after this stage;
    - buffer: earlier task -> the indices of its episodes in the replay buffer.
    """

    protocol: Protocol
    stage: int
    train: NormStats
    replay: Mapping[int, NormStats] = field(default_factory=dict)
    evaluation: Mapping[int, NormStats] = field(default_factory=dict)
    buffer: Mapping[int, Sequence[int]] = field(default_factory=dict)

    def fingerprints(self) -> set[str]:
        return {self.train.fingerprint, *(s.fingerprint for s in self.replay.values()), *(s.fingerprint for s in self.evaluation.values())}


class ProtocolPlanner:
    """Answers, for one task stream, which statistics each protocol uses at each stage."""

    def __init__(
        self,
        protocol: Protocol | str,
        tasks: Sequence[Sequence[Episode]],
        action_names: Sequence[str],
        state_names: Sequence[str],
        *,
        calibration: NormStats | None = None,
        replay: ReplayBuffer | None = None,
        seed: int = 0,
        expansion: float = EXPANSION_FACTOR,
    ) -> None:
        self.protocol = Protocol.parse(protocol)
        if not tasks or any(len(t) == 0 for t in tasks):
            raise ProtocolError("every task of the stream needs at least one episode")
        if self.protocol.needs_calibration and calibration is None:
            raise ProtocolError(f"{self.protocol.value} needs the calibration statistics q(C)")
        self.tasks = [list(t) for t in tasks]
        self.task_names = [t[0].task for t in self.tasks]
        self.action_names = tuple(action_names)
        self.state_names = tuple(state_names)
        self.calibration = calibration
        self.replay = replay or ReplayBuffer.for_stream([len(t) for t in self.tasks], seed)
        self.expansion = expansion
        self._task_stats: dict[int, NormStats] = {}

    @property
    def stages(self) -> int:
        return len(self.tasks)

    def task_stats(self, task: int) -> NormStats:
        """q(D_j), computed once per task."""
        if task not in self._task_stats:
            episodes = self.tasks[task]
            self._task_stats[task] = stats_from_episodes(
                episodes, self.action_names, self.state_names, f"q(D_{task + 1})",
                {"source": "task demonstrations", "task": self.task_names[task], "stage": task + 1,
                 "episodes": len(episodes), "bags": sorted({e.source for e in episodes if e.source})},
            )
        return self._task_stats[task]

    def buffer_episodes(self, stage: int) -> list[Episode]:
        return [self.tasks[task][i] for task, idx in self.replay.contents(stage).items() for i in idx]

    def _fixed(self) -> NormStats:
        if self.protocol is Protocol.ANS_II:
            return self.task_stats(0)
        assert self.calibration is not None
        if self.protocol is Protocol.FAN:
            return self.calibration
        cal = self.calibration
        return NormStats(
            cal.action.expanded(self.expansion), cal.state.expanded(self.expansion), Protocol.FAN_EXP.value,
            {"derived_from": cal.fingerprint, "expansion": self.expansion, **dict(cal.provenance)}, cal.eps,
        )

    def plan(self, stage: int) -> StagePlan:
        """Stage k (1-based): statistics for training on D_k, replaying B_{k-1}, and evaluating tasks 1..k."""
        if not 1 <= stage <= self.stages:
            raise ProtocolError(f"stage must be in 1..{self.stages}, got {stage}")
        k = stage - 1
        seen = range(stage)
        buffer = self.replay.contents(stage)
        p = self.protocol
        if p in (Protocol.ANS_II, Protocol.FAN, Protocol.FAN_EXP):
            fixed = self._fixed()
            return StagePlan(p, stage, fixed, {j: fixed for j in buffer}, {j: fixed for j in seen}, buffer)
        if p is Protocol.ANS_IV:
            dynamic = stats_from_episodes(
                self.tasks[k] + self.buffer_episodes(stage), self.action_names, self.state_names, f"q_dyn_{stage}",
                {"source": "current task and replay buffer", "stage": stage,
                 "buffer": {self.task_names[j]: idx for j, idx in buffer.items()}},
            )
            return StagePlan(p, stage, dynamic, {j: dynamic for j in buffer}, {j: dynamic for j in seen}, buffer)
        per_task = {j: self.task_stats(j) for j in seen}
        if p is Protocol.ANS_I:
            return StagePlan(p, stage, per_task[k], {j: per_task[j] for j in buffer}, per_task, buffer)
        if p is Protocol.ANS_III:
            first = self.task_stats(0)
            return StagePlan(p, stage, per_task[k], {j: per_task[j] for j in buffer}, {j: first for j in seen}, buffer)
        raise ProtocolError(f"no plan for protocol {p}")  # pragma: no cover - the enum is exhaustive
