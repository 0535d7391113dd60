"""Held-out probes: how well a learner still fits each task, measured while it trains.

A probe is the training objective of the learner's acting weights on demonstration episodes it never trains on
(a few per task, recorded from their own initial states), normalized with the statistics the run trains that
task under at that moment. Measured every few optimizer steps through a task stream, it shows when an earlier
task's fit degrades (forgetting) and when it jumps at a stage boundary because its statistics changed
(fan_ros.study writes the curve into each run; its report draws retention.png).

The flow head's loss draws noise and flow times: every probe of a task uses a generator seeded by (seed, task)
alone (`probe_seed`), so two probes of one task differ only in the weights (and the statistics), never in the
draws, and the same task under two protocols is probed with the same numbers.
"""

from __future__ import annotations

import zlib
from typing import Any, Mapping, Sequence

import numpy as np

from ..core.protocols import Episode
from ..core.stats_file import NormStats
from .errors import TrainingError
from .features import ObservationSpec, episode_arrays
from .train import Learner

__all__ = ["probe_seed", "HeldoutProbe"]


def probe_seed(seed: int, task: str) -> int:
    """The generator seed of every probe of `task` in a run of study seed `seed`."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(task.encode())]).generate_state(1)[0])


class HeldoutProbe:
    """Held-out episodes per task name, and the loss of a learner on them under given statistics."""

    def __init__(self, episodes: Mapping[str, Sequence[Episode]], spec: ObservationSpec, chunk: int,
                 seed: int) -> None:
        empty = sorted(task for task, e in episodes.items() if not e)
        if empty:
            raise TrainingError(f"held-out probes need at least one episode per task; none for {empty}")
        self.episodes = {task: list(e) for task, e in episodes.items()}
        self.spec, self.chunk, self.seed = spec, int(chunk), int(seed)
        self._arrays: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}

    @property
    def tasks(self) -> list[str]:
        return list(self.episodes)

    def arrays(self, task: str, stats: NormStats) -> tuple[np.ndarray, np.ndarray]:
        """`task`'s held-out (observations, target chunks) under `stats` (normalized once per statistics)."""
        if task not in self.episodes:
            raise TrainingError(f"no held-out episodes of {task!r} (held out: {self.tasks})")
        key = (task, stats.fingerprint)
        if key not in self._arrays:
            self._arrays[key] = episode_arrays(self.episodes[task], stats, self.spec, self.chunk)
        return self._arrays[key]

    def measure(self, learner: Learner, stats: Mapping[str, NormStats]) -> dict[str, float]:
        """Task -> held-out loss of `learner` for each task of `stats` (task -> its statistics now)."""
        return {task: learner.heldout_loss(self.arrays(task, s), probe_seed(self.seed, task))
                for task, s in stats.items()}

    def recorder(self, learner: Learner, stats: Mapping[str, NormStats], into: list[dict[str, Any]],
                 **fields: Any):
        """A `Learner.fit(probe=...)` callback appending {**fields, step, task, heldout_loss} to `into`."""
        def probe(step: int) -> None:
            for task, loss in self.measure(learner, stats).items():
                into.append({**fields, "step": int(step), "task": task, "heldout_loss": loss})

        return probe
