"""Scoring a learned policy on a simulated task: rollouts through the deployment pipeline.

The controller runs the policy node's own runtime (fan_ros.policy.runtime.PolicyRuntime): normalize the measured
state with the evaluation statistics, add the context and the task (and, for a policy with an image encoder, the
cameras' frames), sample an action chunk, and turn each normalized action into joint targets with
`ActionPipeline` (denormalize, single-arm clamp, per-step delta and joint limits). It replans every `execute`
control steps (open-loop chunk execution in between).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core.embodiment import Embodiment
from ..core.errors import DimensionError
from ..core.stats_file import NormStats
from ..policy.context import context_row, episode_phases
from ..policy.remote import LocalPolicy
from ..policy.runtime import LearnerBackend, PolicyRuntime
from ..policy.train import Learner

__all__ = ["Evaluation", "PolicyController", "evaluate", "evaluate_checkpoint"]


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
    """A learner driving the simulated robot through the deployed policy's runtime (fan_ros.policy.runtime): the
    state normalized under `stats`, the context from the simulator (what perception gives the node), a chunk
    every `execute` control steps, and each action through the same safety pipeline the `policy` node runs."""

    def __init__(self, learner: Learner | None, stats: NormStats, embodiment: Embodiment, task, world, *,
                 execute: int, seed: int, runner=None, expected: str | None = None) -> None:
        """`learner`'s weights as they train, or (learner None) `runner`, a deployed checkpoint's LocalPolicy whose
        statistics must have fingerprint `expected`, as the policy node demands."""
        from sim_bridge.scenes import observed_objects
        from sim_bridge.world import camera_of_namespace

        self.task, self.world = task, world
        self.objects = observed_objects(task.scene)
        if learner is not None:
            runner = LocalPolicy(LearnerBackend(learner, torch.Generator().manual_seed(int(seed)), task.name))
        spec = runner.backend.spec
        chunk = learner.config.chunk if learner is not None else int(runner.backend.metadata.model["chunk"])
        self.cameras = {c: camera_of_namespace(c) for c in spec.cameras}  # namespace -> simulated camera
        self.image_size = spec.image_size
        self.runtime = PolicyRuntime(runner, embodiment, expected=expected, single_arm=task.single_arm,
                                     replan_every=max(1, min(int(execute), chunk)))
        self.runtime.accept(stats, "the evaluation statistics")
        if not self.runtime.has_stats:
            raise DimensionError(f"evaluation statistics {stats.fingerprint}: {self.runtime.stats_problem}")
        self.active = embodiment.single_arm_mask if task.single_arm else np.ones(embodiment.dim, dtype=bool)
        self.step = 0

    def _context(self) -> np.ndarray:
        tcp = [self.world.link_pose(arm, "tcp")[0] for arm in ("left", "right")]
        return context_row(tcp, self.world.object_poses(), self.objects, float(episode_phases(self.step, self.task.horizon)))

    def _images(self) -> dict[str, np.ndarray]:
        """What the sim bridge would publish, rendered at the encoder's size."""
        return {c: self.world.render(name, self.image_size, self.image_size) for c, name in self.cameras.items()}

    def __call__(self, obs: dict) -> np.ndarray:
        self.step = int(obs["step"])
        decision = self.runtime.tick(np.asarray(obs["q"], dtype=np.float64), images=self._images, context=self._context)
        return decision.targets

    @property
    def nonfinite(self) -> int:
        return self.runtime.nonfinite

    def saturation(self) -> float:
        counters = self.runtime.counters
        ticks = max(counters.ticks, 1)
        return float(counters.saturated[self.active].sum() / (ticks * self.active.sum()))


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


def evaluate_checkpoint(checkpoint: str, stats: NormStats, embodiment: Embodiment, task, seeds, *, execute: int,
                        noise_seed: int = 0, gif_dir=None, on_rollout=None) -> Evaluation:
    """A saved checkpoint through the deployed runtime, offline (what `fan_ros sim eval` runs): per seed, a fresh
    world as the sim bridge makes it (seed, the task's scene) and the task reset from that seed; the statistics
    must be the checkpoint's own (by fingerprint, as the policy node refuses others). The flow head's noise is
    seeded from (noise_seed, seed). With `gif_dir`, each rollout's front camera is written as seed_<seed>.gif.
    `on_rollout(seed, score)` follows the rollouts."""
    from pathlib import Path

    from sim_bridge.tasks import rollout
    from sim_bridge.world import BimanualWorld

    from ..policy.runtime import checkpoint_runner

    runner, _ = checkpoint_runner(checkpoint, task=task.name if task.name in _tasks_of(checkpoint) else "")
    scores, saturation, nonfinite = [], [], 0
    for seed in seeds:
        torch.manual_seed(int(noise_seed) * 1_000_003 + int(seed))  # the backend samples from torch's own stream
        with BimanualWorld(int(seed), task.scene, renderer="tiny") as world:
            controller = PolicyController(None, stats, embodiment, task, world, execute=execute, seed=int(seed),
                                          runner=runner, expected=runner.server_fingerprint)
            recorder = _FrameRecorder(controller, world) if gif_dir is not None else controller
            score, _ = rollout(world, task, int(seed), recorder, stop_at_full_score=gif_dir is None)
        if gif_dir is not None:
            recorder.write(Path(gif_dir) / f"seed_{int(seed)}.gif", f"{task.name} seed {int(seed)}", score)
        scores.append(float(score))
        saturation.append(controller.saturation())
        nonfinite += controller.nonfinite
        if on_rollout is not None:
            on_rollout(int(seed), float(score))
    return Evaluation(task.name, scores, float(np.mean(saturation)), nonfinite)


def _tasks_of(checkpoint: str) -> list[str]:
    from ..policy.checkpoint import load_metadata

    return list(load_metadata(checkpoint).tasks)


class _FrameRecorder:
    """A controller that also keeps the front camera every third control step (10 Hz), for a GIF."""

    def __init__(self, controller: PolicyController, world, size: tuple[int, int] = (240, 180)) -> None:
        self.controller, self.world, self.size, self.frames = controller, world, size, []

    def __call__(self, obs: dict) -> np.ndarray:
        if int(obs["step"]) % 3 == 0:
            self.frames.append(self.world.render("front", *self.size))
        return self.controller(obs)

    def write(self, path, title: str, score: float) -> None:
        from PIL import Image, ImageDraw

        path.parent.mkdir(parents=True, exist_ok=True)
        images = []
        for k, frame in enumerate(self.frames):
            image = Image.fromarray(np.asarray(frame, dtype=np.uint8)[..., :3])
            ImageDraw.Draw(image).text((4, 4), f"{title}  t={k * 0.1:.1f}s", fill=(255, 255, 255))
            images.append(image)
        if images:
            ImageDraw.Draw(images[-1]).text((4, 16), f"score {score:.0f}", fill=(255, 255, 0))
            images[0].save(path, save_all=True, append_images=images[1:], duration=100, loop=0)
