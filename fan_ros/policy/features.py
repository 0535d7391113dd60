"""What a low-dimensional policy sees: the normalized joint state, optional context features, a task one-hot.

`ObservationSpec` travels in the checkpoint's metadata, so whoever runs the policy builds the very vector it
was trained on: `[normalize(state) (14), context (context_dim), one-hot of the task (len(tasks))]`.
The context is what the simulator knows and a camera would show (object poses, the episode phase: see
fan_ros.study.context); the one-hot stands in for the language prompt of a VLA.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..core.errors import DimensionError
from ..core.protocols import Episode
from ..core.stats_file import NormStats

__all__ = ["ObservationSpec", "encode_observations", "chunk_targets", "episode_arrays"]


@dataclass(frozen=True)
class ObservationSpec:
    state_dim: int = 14
    context_dim: int = 0
    context_layout: str = ""  # what the context columns mean, for humans and for checks
    tasks: tuple[str, ...] = ()  # the one-hot vocabulary (empty: no task input)

    @property
    def dim(self) -> int:
        return self.state_dim + self.context_dim + len(self.tasks)

    def to_json(self) -> dict[str, Any]:
        return {"state_dim": self.state_dim, "context_dim": self.context_dim, "context_layout": self.context_layout,
                "tasks": list(self.tasks)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None, state_dim: int) -> "ObservationSpec":
        if not data:  # checkpoints before the spec existed: the normalized state alone
            return cls(state_dim=state_dim)
        return cls(int(data["state_dim"]), int(data.get("context_dim", 0)), str(data.get("context_layout", "")),
                   tuple(data.get("tasks", ())))

    def task_onehot(self, task: str, rows: int) -> np.ndarray:
        out = np.zeros((rows, len(self.tasks)))
        if self.tasks:
            if task not in self.tasks:
                raise DimensionError(f"task {task!r} is not in the policy's task vocabulary {list(self.tasks)}")
            out[:, self.tasks.index(task)] = 1.0
        return out


def encode_observations(spec: ObservationSpec, normalized_state: np.ndarray, context: np.ndarray | None,
                        task: str) -> np.ndarray:
    """(T, state_dim) normalized states + (T, context_dim) context + task -> (T, spec.dim) float32."""
    normalized_state = np.atleast_2d(np.asarray(normalized_state, dtype=np.float64))
    rows = len(normalized_state)
    if normalized_state.shape[1] != spec.state_dim:
        raise DimensionError(f"state has {normalized_state.shape[1]} dims; the policy expects {spec.state_dim}")
    if spec.context_dim:
        if context is None:
            raise DimensionError(f"the policy needs {spec.context_dim} context features ({spec.context_layout}) "
                                 "but none were given")
        context = np.atleast_2d(np.asarray(context, dtype=np.float64))
        if context.shape != (rows, spec.context_dim):
            raise DimensionError(f"context has shape {context.shape}; the policy expects ({rows}, {spec.context_dim})")
        parts = [normalized_state, context]
    else:
        parts = [normalized_state]
    parts.append(spec.task_onehot(task, rows))
    out = np.concatenate(parts, axis=1).astype(np.float32)
    if not np.all(np.isfinite(out)):
        raise DimensionError(f"observation of task {task!r} is not finite")
    return out


def chunk_targets(actions: np.ndarray, chunk: int) -> np.ndarray:
    """(T, D) -> (T, chunk, D): the next `chunk` actions from each step, the last one repeated at the end."""
    index = np.minimum(np.arange(len(actions))[:, None] + np.arange(chunk)[None, :], len(actions) - 1)
    return actions[index]


def _aligned(episode: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(states, actions), one state per action: the state each action was taken from."""
    if len(episode.states) != len(episode.actions):
        raise DimensionError(f"episode of {episode.task} ({episode.source}): {len(episode.states)} states for "
                             f"{len(episode.actions)} actions; load it with at_actions=True")
    return episode.states, episode.actions


def episode_arrays(episodes: Sequence[Episode], stats: NormStats, spec: ObservationSpec,
                   chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """Training arrays under `stats`: observations (N, spec.dim) and normalized action chunks (N, chunk, 14)."""
    if not episodes:
        raise DimensionError("no episodes to train on")
    state_norm = stats.normalizer("state", warn=False)
    action_norm = stats.normalizer("action", warn=False)
    obs, targets = [], []
    for episode in episodes:
        states, actions = _aligned(episode)
        obs.append(encode_observations(spec, state_norm.normalize(states), episode.context, episode.task))
        targets.append(chunk_targets(action_norm.normalize(actions), chunk).astype(np.float32))
    return np.concatenate(obs), np.concatenate(targets)
