"""Experience-replay bookkeeping, exactly as the paper's setup.

At stage k > 1 the buffer B_{k-1} holds episodes of every previous task; its total capacity is 0.2 x the
per-task demonstration count, split uniformly over the k - 1 previous tasks. A training batch comes from the
buffer with probability f_r = 0.2, from the current task's data otherwise. Everything is deterministic under
a seed. A task's kept episodes only shrink as stages go on (the buffer drops, it never re-collects): each
task's episodes are shuffled once and the buffer keeps a prefix of that order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import ProtocolError

__all__ = ["BUFFER_FRACTION", "REPLAY_PROBABILITY", "buffer_allocation", "ReplayBuffer", "BatchSourceSampler"]

#: Buffer capacity as a share of the per-task demonstration count.
BUFFER_FRACTION = 0.2
#: Probability that a training batch is drawn from the replay buffer (f_r).
REPLAY_PROBABILITY = 0.2


def buffer_allocation(per_task_demos: int, previous_tasks: int, fraction: float = BUFFER_FRACTION) -> list[int]:
    """Episodes kept per previous task: round(fraction x per_task_demos) split uniformly.

    The remainder goes to the earliest tasks; every previous task keeps at least one episode, so a tiny
    dataset still replays each task it has seen.
    """
    if per_task_demos < 1:
        raise ProtocolError(f"per_task_demos must be >= 1, got {per_task_demos}")
    if previous_tasks < 0:
        raise ProtocolError(f"previous_tasks must be >= 0, got {previous_tasks}")
    if previous_tasks == 0:
        return []
    capacity = int(round(fraction * per_task_demos))
    base, remainder = divmod(capacity, previous_tasks)
    return [max(1, base + (1 if j < remainder else 0)) for j in range(previous_tasks)]


@dataclass(frozen=True)
class ReplayBuffer:
    """Which episodes of which previous tasks the buffer holds at each stage of a stream."""

    episode_counts: tuple[int, ...]  # episodes available per task, in stream order
    per_task_demos: int
    seed: int
    fraction: float = BUFFER_FRACTION

    @classmethod
    def for_stream(cls, episode_counts: Sequence[int], seed: int, per_task_demos: int | None = None) -> "ReplayBuffer":
        counts = tuple(int(c) for c in episode_counts)
        if not counts or min(counts) < 1:
            raise ProtocolError(f"every task needs at least one episode, got counts {list(counts)}")
        demos = int(per_task_demos) if per_task_demos is not None else int(np.median(counts))
        return cls(counts, demos, int(seed))

    def _order(self, task: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, task])
        return rng.permutation(self.episode_counts[task])

    def contents(self, stage: int) -> dict[int, list[int]]:
        """B_{stage-1}: for each previous task index (0-based), the kept episode indices. Stages are 1-based."""
        if not 1 <= stage <= len(self.episode_counts):
            raise ProtocolError(f"stage must be in 1..{len(self.episode_counts)}, got {stage}")
        # Keep a prefix no longer than at any earlier stage: what the buffer dropped is gone.
        kept: dict[int, int] = {}
        for s in range(2, stage + 1):
            for task, n in enumerate(buffer_allocation(self.per_task_demos, s - 1, self.fraction)):
                n = min(n, self.episode_counts[task])
                kept[task] = min(kept.get(task, n), n)
        return {task: sorted(int(i) for i in self._order(task)[:n]) for task, n in kept.items()}


class BatchSourceSampler:
    """Draws, per training step, whether the batch comes from the replay buffer (prob. f_r) or D_k."""

    def __init__(self, seed: int, probability: float = REPLAY_PROBABILITY) -> None:
        if not 0.0 <= probability <= 1.0:
            raise ProtocolError(f"replay probability must be in [0, 1], got {probability}")
        self.probability = probability
        self._rng = np.random.default_rng(seed)

    def draw(self, steps: int, buffer_available: bool = True) -> np.ndarray:
        """Boolean per step: True = from the buffer. Always False when there is no buffer (stage 1)."""
        draws = self._rng.random(steps) < self.probability
        return draws if buffer_available else np.zeros(steps, dtype=bool)
