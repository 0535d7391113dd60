"""Policy checkpoints: a folder with `model.safetensors` (weights) and `metadata.json` (everything else).

The metadata carries the fingerprint of the statistics the policy was trained under; the policy node
refuses to act under any other coordinate system. Loading never unpickles anything.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..core.errors import FanError
from ..core.jsonio import read_json

__all__ = ["CheckpointError", "CheckpointMetadata", "save_checkpoint", "load_metadata", "FORMAT"]

FORMAT = "fan_ros/policy@1"
WEIGHTS = "model.safetensors"
METADATA = "metadata.json"


class CheckpointError(FanError, ValueError):
    """A checkpoint folder is missing, incomplete or malformed; the message names the file."""


@dataclass(frozen=True)
class CheckpointMetadata:
    fingerprint: str  # sha256:... of the statistics the targets were normalized with
    protocol: str
    model: Mapping[str, Any]  # architecture: kind and sizes
    tasks: tuple[str, ...] = ()
    single_arm: bool = False
    embodiment: str = "piper_x_bimanual"
    training: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "fingerprint": self.fingerprint, "protocol": self.protocol, "model": dict(self.model),
            "tasks": list(self.tasks), "single_arm": self.single_arm, "embodiment": self.embodiment,
            "training": dict(self.training),
        }

    @classmethod
    def from_json(cls, data: Any, source: str) -> "CheckpointMetadata":
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise CheckpointError(f"{source}: not a fan_ros policy checkpoint (format {FORMAT!r} expected)")
        for key in ("fingerprint", "protocol", "model"):
            if key not in data:
                raise CheckpointError(f"{source}: '{key}' is missing")
        if not str(data["fingerprint"]).startswith("sha256:"):
            raise CheckpointError(f"{source}: 'fingerprint' must be a sha256:... statistics fingerprint")
        return cls(str(data["fingerprint"]), str(data["protocol"]), dict(data["model"]), tuple(data.get("tasks", ())),
                   bool(data.get("single_arm", False)), str(data.get("embodiment", "piper_x_bimanual")), dict(data.get("training", {})))


def save_checkpoint(folder: str | os.PathLike[str], tensors: Mapping[str, Any], metadata: CheckpointMetadata) -> Path:
    """Write weights and metadata into a new folder (an existing checkpoint is never overwritten)."""
    from safetensors.torch import save_file

    folder = Path(folder)
    if (folder / METADATA).exists() or (folder / WEIGHTS).exists():
        raise CheckpointError(f"{folder}: holds a checkpoint already; choose a new folder")
    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(folder / WEIGHTS),
              metadata={"fingerprint": metadata.fingerprint})
    (folder / METADATA).write_text(json.dumps(metadata.to_json(), indent=2) + "\n")
    return folder


def load_metadata(folder: str | os.PathLike[str]) -> CheckpointMetadata:
    path = Path(folder) / METADATA
    data = read_json(path, CheckpointError, missing=f"no such file (is {folder} a checkpoint folder?)")
    return CheckpointMetadata.from_json(data, str(path))


def load_tensors(folder: str | os.PathLike[str]) -> dict[str, Any]:
    from safetensors.torch import load_file

    path = Path(folder) / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    try:
        return load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for damaged files
        raise CheckpointError(f"{path}: cannot read weights ({exc})") from exc
