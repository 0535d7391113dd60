"""Behaviour cloning in normalized coordinates: the statistics decide what the numbers mean, the model only
ever sees normalized states and predicts normalized actions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from ..core.protocols import Episode
from ..core.stats_file import NormStats
from .checkpoint import CheckpointMetadata, save_checkpoint
from .models import MlpPolicy

__all__ = ["TrainConfig", "chunk_targets", "train_bc"]


@dataclass(frozen=True)
class TrainConfig:
    chunk: int = 1
    hidden: int = 128
    layers: int = 2
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0


def chunk_targets(actions: np.ndarray, chunk: int) -> np.ndarray:
    """(T, D) -> (T, chunk, D): the next `chunk` actions from each step, the last one repeated at the end."""
    index = np.minimum(np.arange(len(actions))[:, None] + np.arange(chunk)[None, :], len(actions) - 1)
    return actions[index]


def _align(episode: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(states, actions) one per action: as loaded with `at_actions`, or else the episode's states resampled
    to its action count (both are time-ordered; an approximation, so prefer at_actions)."""
    if len(episode.states) == len(episode.actions):
        return episode.states, episode.actions
    index = np.linspace(0, len(episode.states) - 1, len(episode.actions)).round().astype(int)
    return episode.states[index], episode.actions


def train_bc(episodes: Sequence[Episode], stats: NormStats, config: TrainConfig, protocol: str, out: str,
             tasks: Sequence[str] = (), single_arm: bool = False) -> tuple[MlpPolicy, float]:
    """Fit an MLP from normalized states to normalized action chunks; save a checkpoint; return (model, loss)."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    states, targets = [], []
    for episode in episodes:
        s, a = _align(episode)
        states.append(stats.normalizer("state", warn=False).normalize(s))
        targets.append(chunk_targets(stats.normalizer("action", warn=False).normalize(a), config.chunk))
    x = torch.tensor(np.concatenate(states), dtype=torch.float32)
    y = torch.tensor(np.concatenate(targets), dtype=torch.float32)
    model = MlpPolicy(x.shape[1], y.shape[2], config.chunk, config.hidden, config.layers)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr)
    loss = torch.tensor(0.0)
    for _ in range(config.steps):
        batch = torch.from_numpy(rng.integers(0, len(x), config.batch_size))
        loss = torch.nn.functional.mse_loss(model(x[batch]), y[batch])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    metadata = CheckpointMetadata(
        fingerprint=stats.fingerprint, protocol=protocol, model=model.config(), tasks=tuple(tasks), single_arm=single_arm,
        training={"samples": int(len(x)), "episodes": len(episodes), "steps": config.steps, "final_loss": loss.item(),
                  "seed": config.seed, "objective": "mse on normalized action chunks"},
    )
    save_checkpoint(out, model.state_dict(), metadata)
    return model, loss.item()
