"""Scoring a learned policy on a simulated task: rollouts through the deployment pipeline.

The controller is the policy node's path in miniature: normalize the measured state with the evaluation
statistics, add the context and the task (and, for a policy with an image encoder, the cameras' frames), sample an action chunk, and turn each normalized action into joint
targets with `ActionPipeline` (denormalize, single-arm clamp, per-step delta and joint limits), the same code
the `policy` node runs. It replans every `execute` control steps (open-loop chunk execution in between).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core.deploy import ActionPipeline, SafetyCounters
from ..core.embodiment import Embodiment
from ..core.errors import NonFiniteError
from ..core.stats_file import NormStats
from ..policy.features import encode_observations, prepare_images
from ..policy.train import Learner
from ..policy.context import context_row, episode_phases

__all__ = ["Evaluation", "PolicyController", "evaluate"]


@dataclass(frozen=True)
class Evaluation:
    task: str
    scores: list[float]
    saturation: float  # share of executed normalized action entries outside [-1, 1] (active dims)
    nonfinite: int

    @property
    def mean(self) -> float:
        return float(np.mean(self.scores))


class PolicyController:
    def __init__(self, learner: Learner, stats: NormStats, embodiment: Embodiment, task, world, *,
                 execute: int, seed: int) -> None:
        self.learner, self.task, self.world = learner, task, world
        self.pipeline = ActionPipeline(stats, embodiment, single_arm=task.single_arm)
        self.active = embodiment.single_arm_mask if task.single_arm else np.ones(embodiment.dim, dtype=bool)
        from sim_bridge.scenes import observed_objects
        from sim_bridge.world import camera_of_namespace

        self.objects = observed_objects(task.scene)
        self.cameras = {c: camera_of_namespace(c) for c in learner.spec.cameras}  # namespace -> simulated camera
        self.execute = max(1, min(int(execute), learner.config.chunk))
        self.generator = torch.Generator().manual_seed(int(seed))
        self.counters = SafetyCounters(embodiment.dim)
        self.nonfinite = 0
        self.chunk: np.ndarray | None = None
        self.index = 0

    def __call__(self, obs: dict) -> np.ndarray:
        measured = np.asarray(obs["q"], dtype=np.float64)
        if self.chunk is None or self.index >= self.execute:
            tcp = [self.world.link_pose(arm, "tcp")[0] for arm in ("left", "right")]
            context = context_row(tcp, self.world.object_poses(), self.objects,
                                  float(episode_phases(int(obs["step"]), self.task.horizon)))
            x = encode_observations(self.learner.spec, self.pipeline.normalize_state(measured)[None, :],
                                    context[None, :], self.task.name)
            images = None
            if self.cameras:  # what the sim bridge would publish, rendered at the encoder's size
                size = self.learner.spec.image_size
                images = prepare_images(self.learner.spec, {c: self.world.render(name, size, size)
                                                            for c, name in self.cameras.items()})
            self.chunk = self.learner.act(x, self.generator, images)[0]
            self.index = 0
        normalized = self.chunk[self.index]
        self.index += 1
        try:
            command = self.pipeline.command(normalized, measured)
        except NonFiniteError:
            self.nonfinite += 1
            return self.pipeline.hold(measured)
        self.counters.add(command)
        return command.targets

    def saturation(self) -> float:
        ticks = max(self.counters.ticks, 1)
        return float(self.counters.saturated[self.active].sum() / (ticks * self.active.sum()))


def evaluate(learner: Learner, stats: NormStats, embodiment: Embodiment, task, world, seeds, *,
             execute: int = 4, noise_seed: int = 0) -> Evaluation:
    """Mean rubric score of `len(seeds)` rollouts (initial states from the seeds) under `stats`; the flow
    head's noise is seeded from (noise_seed, rollout seed). A rollout ends when its rubric reaches 100."""
    from sim_bridge.tasks import rollout

    scores, saturation, nonfinite = [], [], 0
    for seed in seeds:
        controller = PolicyController(learner, stats, embodiment, task, world, execute=execute,
                                      seed=int(noise_seed) * 1_000_003 + int(seed))
        score, _ = rollout(world, task, int(seed), controller, stop_at_full_score=True)
        scores.append(float(score))
        saturation.append(controller.saturation())
        nonfinite += controller.nonfinite
    return Evaluation(task.name, scores, float(np.mean(saturation)), nonfinite)
