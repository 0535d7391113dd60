"""Small policies. `MlpPolicy`: normalized state -> a chunk of normalized actions (regression head).

Issue-4 work adds the flow-matching head; every model maps normalized inputs to normalized outputs, so the
coordinate system is entirely the statistics' business.
"""

from __future__ import annotations

from typing import Any, Mapping

import torch
from torch import nn

__all__ = ["MlpPolicy", "build_model"]


class MlpPolicy(nn.Module):
    def __init__(self, state_dim: int, action_dim: int, chunk: int = 1, hidden: int = 128, layers: int = 2) -> None:
        super().__init__()
        self.state_dim, self.action_dim, self.chunk = state_dim, action_dim, chunk
        blocks: list[nn.Module] = []
        width = state_dim
        for _ in range(layers):
            blocks += [nn.Linear(width, hidden), nn.GELU()]
            width = hidden
        blocks.append(nn.Linear(width, action_dim * chunk))
        self.net = nn.Sequential(*blocks)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """(B, state_dim) -> (B, chunk, action_dim)."""
        return self.net(state).view(-1, self.chunk, self.action_dim)

    def config(self) -> dict[str, Any]:
        hidden = self.net[0].out_features
        layers = sum(isinstance(m, nn.Linear) for m in self.net) - 1
        return {"kind": "mlp", "state_dim": self.state_dim, "action_dim": self.action_dim, "chunk": self.chunk,
                "hidden": hidden, "layers": layers}


def build_model(config: Mapping[str, Any]) -> nn.Module:
    kind = config.get("kind")
    if kind == "mlp":
        return MlpPolicy(int(config["state_dim"]), int(config["action_dim"]), int(config.get("chunk", 1)),
                         int(config.get("hidden", 128)), int(config.get("layers", 2)))
    raise ValueError(f"unknown model kind {kind!r} in checkpoint metadata")
