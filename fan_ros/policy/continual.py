"""Continual fine-tuning over a task stream with experience replay, exactly as the paper's setup.

One `Learner` (model + optimizer) is carried through the stages. At stage k the current task's data D_k is
normalized with the protocol's training statistics; at k > 1 the replay buffer B_{k-1} holds episodes of all
previous tasks (capacity 0.2 x the per-task demonstration count, split uniformly: fan_ros.core.replay), each
task's episodes normalized with the protocol's replay statistics for that task; each optimizer step draws its
batch from the buffer with probability f_r = 0.2, otherwise from D_k. Which statistics are which is the
`ProtocolPlanner`'s answer (fan_ros.core.protocols), so every protocol runs through the very same code.

With held-out episodes per task (never trained on, never in the buffer, not in any statistics) and
`probe_every` > 0, each stage probes (fan_ros.policy.probes) every task seen so far and the current one every
`probe_every` optimizer steps and at the stage's start and end: the current task under the stage's training
statistics, each earlier task under the statistics the stage replays it with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..core.protocols import Episode, ProtocolPlanner, StagePlan
from ..core.stats_file import NormStats
from ..core.replay import BatchSourceSampler
from .features import ObservationSpec, episode_arrays
from .train import FitReport, Learner, TrainConfig
from .errors import TrainingError
from .probes import HeldoutProbe

__all__ = ["StageReport", "ContinualTrainer"]


@dataclass(frozen=True)
class StageReport:
    stage: int
    task: str
    plan: StagePlan
    fit: FitReport
    current_samples: int
    buffer_samples: int
    buffer_episodes: dict[str, int]
    # {stage, step (of this stage), task, heldout_loss} per probe (empty without held-out episodes)
    probes: tuple[dict[str, Any], ...] = ()


class ContinualTrainer:
    def __init__(self, planner: ProtocolPlanner, spec: ObservationSpec, config: TrainConfig, seed: int = 0,
                 init=None, heldout: Sequence[Sequence[Episode]] | None = None, probe_every: int = 0) -> None:
        """`init`: the weights of a pretrained base to fine-tune (None: from scratch). `heldout`: per task of the
        stream, episodes to probe on every `probe_every` steps (None or 0: no probes)."""
        self.planner, self.spec, self.config, self.seed = planner, spec, config, int(seed)
        self.learner = Learner(spec, config, action_dim=len(planner.action_names), init=init)
        self.stage = 0
        self.probe_every = int(probe_every)
        if self.probe_every < 0:
            raise TrainingError(f"probe_every must be >= 0, got {probe_every}")
        self.probe: HeldoutProbe | None = None
        if heldout is not None and self.probe_every > 0:
            if len(heldout) != planner.stages:
                raise TrainingError(f"held-out episodes for {len(heldout)} tasks; the stream has {planner.stages}")
            self.probe = HeldoutProbe(dict(zip(planner.task_names, heldout)), spec, config.chunk, self.seed)

    def probe_statistics(self, plan: StagePlan) -> dict[str, NormStats]:
        """Task name -> the statistics stage `plan.stage` trains it under: the current task's training
        statistics, each earlier task's replay statistics (every earlier task is in the buffer)."""
        k = plan.stage - 1
        out = {}
        for j in range(k):
            if j not in plan.replay:
                raise TrainingError(f"stage {plan.stage} does not replay task {j + 1}: no statistics to probe it under")
            out[self.planner.task_names[j]] = plan.replay[j]
        out[self.planner.task_names[k]] = plan.train
        return out

    def adopt_stage(self, stage: int, state, fit: FitReport,
                    probes: Sequence[Mapping[str, Any]] = ()) -> StageReport:
        """Take stage `stage` as trained elsewhere (a learner's `training_state` after exactly the training this
        stage would do, e.g. the single-task reference of the stream's first task) instead of training it;
        `probes`, that training's ({step, task, heldout_loss}), become the stage's."""
        if stage != self.stage + 1:
            raise TrainingError(f"stages run in order: stage {self.stage + 1} is next, not {stage}")
        plan = self.planner.plan(stage)
        if plan.buffer:
            raise TrainingError(f"stage {stage} replays earlier tasks; only a stage without replay can be adopted")
        self.learner.load_training_state(state)
        self.stage = stage
        current = sum(len(e.actions) for e in self.planner.tasks[stage - 1])  # the rows train_stage would have made
        return StageReport(stage, self.planner.task_names[stage - 1], plan, fit, current, 0, {},
                           tuple({"stage": stage, **dict(p)} for p in probes))

    def train_stage(self, stage: int, steps: int | None = None) -> StageReport:
        """Fine-tune on stage `stage` (1-based; stages must come in order)."""
        if stage != self.stage + 1:
            raise TrainingError(f"stages run in order: stage {self.stage + 1} is next, not {stage}")
        plan = self.planner.plan(stage)
        k = stage - 1
        chunk = self.config.chunk
        current = episode_arrays(self.planner.tasks[k], plan.train, self.spec, chunk)
        buffer = None
        kept: dict[str, int] = {}
        if plan.buffer:
            parts = [episode_arrays([self.planner.tasks[j][i] for i in idx], plan.replay[j], self.spec, chunk)
                     for j, idx in plan.buffer.items()]
            buffer = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
            kept = {self.planner.task_names[j]: len(idx) for j, idx in plan.buffer.items()}
        steps = self.config.steps if steps is None else int(steps)
        sources = BatchSourceSampler(np.random.SeedSequence([self.seed, stage]).generate_state(1)[0]).draw(
            steps, buffer_available=buffer is not None)
        probes: list[dict[str, Any]] = []
        recorder = (None if self.probe is None else
                    self.probe.recorder(self.learner, self.probe_statistics(plan), probes, stage=stage))
        fit = self.learner.fit(current, steps, buffer, sources, probe=recorder, probe_every=self.probe_every)
        self.stage = stage
        return StageReport(stage, self.planner.task_names[k], plan, fit, len(current[0]),
                           0 if buffer is None else len(buffer[0]), kept, tuple(probes))
