"""Behaviour cloning in normalized coordinates: the statistics decide what the numbers mean, the model only
ever sees normalized states and predicts normalized action chunks.

`Learner` owns a model and its optimizer and trains on batches drawn from one or more sources (the current
task's data, the replay buffer); `train_bc` is the single-task case plus a checkpoint. The continual
experience-replay trainer (fan_ros.policy.continual) keeps one Learner across the stages of a stream.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from ..core.errors import FanError
from ..core.protocols import Episode
from ..core.stats_file import NormStats
from .checkpoint import CheckpointMetadata, save_checkpoint
from .features import ObservationSpec, episode_arrays, episode_images
from .models import HEADS, build_model

__all__ = ["TrainConfig", "Learner", "FitReport", "train_bc", "save_learner"]


@dataclass(frozen=True)
class TrainConfig:
    head: str = "flow"  # "flow" (flow matching, as pi0/pi0.5) or "mlp" (MSE regression)
    chunk: int = 1
    hidden: int = 128
    layers: int = 2
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0
    integration_steps: int = 10  # flow head: Euler steps from noise to actions
    prediction: str = "sample"  # flow head: what the network outputs, "sample" (the clean chunk) or "velocity"

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise FanError(f"unknown action head {self.head!r}; choose one of {sorted(HEADS)}")
        if min(self.chunk, self.hidden, self.layers, self.batch_size, self.integration_steps) < 1 or self.steps < 0:
            raise FanError(f"training config needs positive sizes and steps >= 0, got {self}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class FitReport:
    steps: int
    samples: int  # training samples drawn (steps x batch size)
    seconds: float
    final_loss: float  # mean loss over the last 10% of steps
    replay_batches: int

    @property
    def samples_per_second(self) -> float:
        return self.samples / self.seconds if self.seconds > 0 else float("nan")


class Learner:
    """A policy model, its optimizer and its random streams; deterministic under config.seed."""

    def __init__(self, spec: ObservationSpec, config: TrainConfig, action_dim: int = 14) -> None:
        torch.manual_seed(config.seed)
        self.spec, self.config = spec, config
        # the same constructor a checkpoint's metadata goes through, so training and loading build one model
        model_config: dict[str, Any] = {"kind": config.head, "state_dim": spec.dim, "action_dim": action_dim,
                                        "chunk": config.chunk, "hidden": config.hidden, "layers": config.layers,
                                        "integration_steps": config.integration_steps, "prediction": config.prediction}
        if spec.cameras:
            model_config["vision"] = {"cameras": len(spec.cameras), "image_size": spec.image_size}
        self.model: torch.nn.Module = build_model(model_config)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.total_steps = 0

    def fit(self, current: tuple[np.ndarray, ...], steps: int,
            buffer: tuple[np.ndarray, ...] | None = None, from_buffer: np.ndarray | None = None) -> FitReport:
        """`steps` optimizer steps; step i draws its batch from `buffer` when from_buffer[i], else from `current`.
        A source is (observations, target chunks) or, for a policy with cameras, (observations, target chunks,
        images) with rows aligned."""
        for source in (current,) + ((buffer,) if buffer is not None else ()):
            if len(source) != (3 if self.spec.cameras else 2) or len({len(a) for a in source}) != 1:
                raise FanError(f"fit: a source must be {'(obs, targets, images)' if self.spec.cameras else '(obs, targets)'} "
                               f"with one row each, got {len(source)} arrays of lengths {[len(a) for a in source]}")
        sources = [tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in current)]
        if buffer is not None:
            sources.append(tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in buffer))
        if from_buffer is None:
            from_buffer = np.zeros(steps, dtype=bool)
        if len(from_buffer) != steps or (from_buffer.any() and buffer is None):
            raise FanError("fit: from_buffer must have one entry per step and needs a buffer where True")
        self.model.train()
        started = time.perf_counter()
        losses = []
        # each fit (a stage of a stream, or a single-task run) decays the learning rate from lr to lr/20 on a
        # cosine, after a short warm-up: fine-tuning that ends at a small rate is what a flow head needs
        warmup = max(1, steps // 20)
        for step in range(steps):
            fraction = step / max(steps - 1, 1)
            scale = min(1.0, (step + 1) / warmup) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * fraction)))
            for group in self.optimizer.param_groups:
                group["lr"] = self.config.lr * scale
            x, y, *images = sources[1 if from_buffer[step] else 0]
            index = torch.from_numpy(self.rng.integers(0, len(x), self.config.batch_size))
            if images:
                loss = self.model.loss(x[index], y[index], self.generator, images[0][index])
            else:
                loss = self.model.loss(x[index], y[index], self.generator)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(loss.item())
        self.total_steps += steps
        self.model.eval()
        tail = losses[-max(1, steps // 10):] if losses else [float("nan")]
        return FitReport(steps, steps * self.config.batch_size, time.perf_counter() - started, float(np.mean(tail)),
                         int(from_buffer.sum()))

    def act(self, obs: np.ndarray, generator: torch.Generator | None = None,
            images: np.ndarray | None = None) -> np.ndarray:
        """(B, spec.dim) observations [+ (B, cameras, S, S, 3) uint8 images] -> (B, chunk, 14) normalized actions."""
        with torch.inference_mode():
            x = torch.from_numpy(np.asarray(obs, dtype=np.float32))
            if self.spec.cameras:
                out = self.model.act(x, generator, None if images is None else torch.from_numpy(np.ascontiguousarray(images)))
            else:
                out = self.model.act(x, generator)
        return out.numpy().astype(np.float64)


def save_learner(learner: Learner, out: str, stats: NormStats, protocol: str, tasks: Sequence[str] = (),
                 single_arm: bool = False, training: Mapping[str, Any] | None = None):
    """A checkpoint of the learner's model, stamped with the statistics' fingerprint and the observation spec."""
    model_config = {**learner.model.config(), "observation": learner.spec.to_json()}
    metadata = CheckpointMetadata(
        fingerprint=stats.fingerprint, protocol=protocol, model=model_config, tasks=tuple(tasks), single_arm=single_arm,
        training={"config": learner.config.to_json(), "optimizer_steps": learner.total_steps, **dict(training or {})},
    )
    return save_checkpoint(out, learner.model.state_dict(), metadata)


def train_bc(episodes: Sequence[Episode], stats: NormStats, config: TrainConfig, protocol: str, out: str,
             tasks: Sequence[str] = (), single_arm: bool = False,
             spec: ObservationSpec | None = None) -> tuple[Learner, float]:
    """Fit a policy on one task's episodes (loaded with at_actions) under `stats`; save a checkpoint;
    return (learner, final loss)."""
    spec = spec or ObservationSpec(state_dim=len(stats.state.names))
    learner = Learner(spec, config, action_dim=len(stats.action.names))
    arrays = episode_arrays(episodes, stats, spec, config.chunk)
    if spec.cameras:
        arrays = (*arrays, episode_images(episodes, spec))
    report = learner.fit(arrays, config.steps)
    save_learner(learner, out, stats, protocol, tasks, single_arm,
                 {"episodes": len(episodes), "final_loss": report.final_loss,
                  "samples_per_second": report.samples_per_second,
                  "objective": "flow matching on normalized action chunks" if config.head == "flow"
                  else "mse on normalized action chunks"})
    return learner, report.final_loss
